//! The two compressions of OpenUSD's crate file: the LZ4 framing of `TfFastCompression` and the
//! integer coding of `Usd_IntegerCompression` (deltas, the commonest delta, 2-bit size codes),
//! followed by that framing.
//!
//! Written here because no crate implements them: they are OpenUSD's own formats (specified by
//! `pxr/base/tf/fastCompression.cpp` and `pxr/usd/usd/integerCoding.cpp`, which this follows
//! byte for byte). The LZ4 block compression itself is the `lz4_flex` crate.
//!
//! - **Framing** ([`fast_compress`]): one byte 0, then one LZ4 block of the whole input (inputs
//!   up to `LZ4_MAX_INPUT_SIZE` = 0x7E00_0000 bytes; larger ones are split in chunks, each with
//!   its `i32` compressed size, the first byte holding the chunk count).
//! - **Integers** ([`compress_i32`]): the `n` values become deltas `d[i] = v[i] − v[i−1]`
//!   (`v[−1] = 0`); the commonest delta `c` (the largest on a tie) is written as an `i32`, then
//!   `⌈2n/8⌉` bytes of 2-bit codes (value `i` in bits `2(i mod 4)` of byte `i / 4`: 0 = `c`,
//!   1 = `i8`, 2 = `i16`, 3 = `i32`), then the deltas that are not `c` in those sizes, in order;
//!   the whole is framed as above. Deltas wrap in 32 bits, as in OpenUSD.

use std::collections::HashMap;

/// LZ4's largest input to one block (`LZ4_MAX_INPUT_SIZE`).
const LZ4_MAX_INPUT: usize = 0x7E00_0000;

/// `input` compressed as `TfFastCompression::CompressToBuffer` does.
pub fn fast_compress(input: &[u8]) -> Vec<u8> {
    if input.len() <= LZ4_MAX_INPUT {
        let block = lz4_flex::block::compress(input);
        let mut out = Vec::with_capacity(block.len() + 1);
        out.push(0);
        out.extend_from_slice(&block);
        return out;
    }
    let chunks: Vec<&[u8]> = input.chunks(LZ4_MAX_INPUT).collect();
    let mut out = vec![chunks.len() as u8];
    for chunk in chunks {
        let block = lz4_flex::block::compress(chunk);
        out.extend_from_slice(&(block.len() as i32).to_le_bytes());
        out.extend_from_slice(&block);
    }
    out
}

/// The integer coding of `values` (not yet framed): common delta, codes, variable-size deltas.
fn encode_i32(values: &[i32]) -> Vec<u8> {
    if values.is_empty() {
        return Vec::new();
    }
    let deltas: Vec<i32> = values
        .iter()
        .scan(0i32, |prev, &v| {
            let d = v.wrapping_sub(*prev);
            *prev = v;
            Some(d)
        })
        .collect();
    let mut counts: HashMap<i32, usize> = HashMap::new();
    let (mut common, mut best) = (0i32, 0usize);
    for &d in &deltas {
        let c = counts.entry(d).or_insert(0);
        *c += 1;
        if *c > best || (*c == best && d > common) {
            common = d;
            best = *c;
        }
    }
    let n_codes = (values.len() * 2).div_ceil(8);
    let mut out = Vec::with_capacity(4 + n_codes + 4 * values.len());
    out.extend_from_slice(&common.to_le_bytes());
    out.resize(4 + n_codes, 0);
    for (i, &d) in deltas.iter().enumerate() {
        let code: u8 = if d == common {
            0
        } else if i8::try_from(d).is_ok() {
            out.push(d as i8 as u8);
            1
        } else if let Ok(m) = i16::try_from(d) {
            out.extend_from_slice(&m.to_le_bytes());
            2
        } else {
            out.extend_from_slice(&d.to_le_bytes());
            3
        };
        out[4 + i / 4] |= code << (2 * (i % 4));
    }
    out
}

/// `values` compressed as `Usd_IntegerCompression::CompressToBuffer` does.
pub fn compress_i32(values: &[i32]) -> Vec<u8> {
    fast_compress(&encode_i32(values))
}

/// `values` (unsigned, as OpenUSD's `_Signed` reinterprets them) compressed as
/// [`compress_i32`].
pub fn compress_u32(values: &[u32]) -> Vec<u8> {
    let signed: Vec<i32> = values.iter().map(|&v| v as i32).collect();
    compress_i32(&signed)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The inverse of [`encode_i32`], as OpenUSD's `_DecodeIntegers` reads it.
    fn decode_i32(data: &[u8], n: usize) -> Vec<i32> {
        let common = i32::from_le_bytes(data[0..4].try_into().unwrap());
        let n_codes = (n * 2).div_ceil(8);
        let mut at = 4 + n_codes;
        let mut prev = 0i32;
        (0..n)
            .map(|i| {
                let d = match (data[4 + i / 4] >> (2 * (i % 4))) & 3 {
                    0 => common,
                    1 => {
                        at += 1;
                        data[at - 1] as i8 as i32
                    }
                    2 => {
                        at += 2;
                        i16::from_le_bytes(data[at - 2..at].try_into().unwrap()) as i32
                    }
                    _ => {
                        at += 4;
                        i32::from_le_bytes(data[at - 4..at].try_into().unwrap())
                    }
                };
                prev = prev.wrapping_add(d);
                prev
            })
            .collect()
    }

    #[test]
    fn the_documented_example_encodes_as_openusd_says() {
        // integerCoding.cpp's example: [123, 124, 125, 100125, 100125, 100126, 100126]
        // → deltas [123, 1, 1, 100000, 0, 1, 0], common 1, codes 01 00 00 11 | 01 00 01.
        let enc = encode_i32(&[123, 124, 125, 100125, 100125, 100126, 100126]);
        assert_eq!(&enc[0..4], &1i32.to_le_bytes());
        assert_eq!(enc[4], 0b11_00_00_01);
        assert_eq!(enc[5], 0b00_01_00_01);
        assert_eq!(enc[6], 123);
        assert_eq!(&enc[7..11], &100000i32.to_le_bytes());
        assert_eq!(&enc[11..], &[0, 0]);
    }

    #[test]
    fn integers_round_trip_through_the_coding_and_lz4() {
        let mut values = vec![0, -1, i32::MAX, i32::MIN, 7, 7, 7, 300, -40000, 5];
        values.extend((0..1000).map(|i| (i * 37) % 1013 - 500));
        let framed = compress_i32(&values);
        assert_eq!(framed[0], 0, "one chunk");
        let raw = lz4_flex::block::decompress(&framed[1..], encode_i32(&values).len()).unwrap();
        assert_eq!(decode_i32(&raw, values.len()), values);
        assert!(compress_i32(&[]).len() <= 2);
    }
}
