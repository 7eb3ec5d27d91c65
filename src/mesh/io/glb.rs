//! The GLB container of glTF 2.0 (binary glTF), shared by the glTF reader ([`super::gltf`]) and
//! the cache's glTF writer.
//!
//! Layout, all integers little-endian `u32`:
//!
//! ```text
//! header   magic "glTF" | version 2 | total length (header and chunks)
//! chunk    length | type "JSON"  | JSON, padded with spaces to a multiple of 4
//! chunk    length | type "BIN\0" | binary buffer, padded with zeros to a multiple of 4 (optional)
//! ```
//!
//! [`split_glb`] reads a container from untrusted bytes: every length is checked against the
//! data, so a truncated or hostile file is an error, never a panic. Chunks of unknown type
//! after the JSON chunk are skipped, as the specification requires.

/// The first four bytes of every GLB file.
pub const MAGIC: [u8; 4] = *b"glTF";
/// The only container version there is.
pub const VERSION: u32 = 2;
/// Chunk type of the JSON chunk.
const CHUNK_JSON: [u8; 4] = *b"JSON";
/// Chunk type of the binary buffer chunk.
const CHUNK_BIN: [u8; 4] = *b"BIN\0";
/// Header bytes before the first chunk.
const HEADER: usize = 12;

/// Whether `data` starts like a GLB container (its magic).
pub fn is_glb(data: &[u8]) -> bool {
    data.starts_with(&MAGIC)
}

/// A GLB container would be longer than its `u32` length field can say (4 GiB).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct GlbTooLarge {
    /// The length the container would have, in bytes.
    pub bytes: usize,
}

/// The GLB container of the glTF JSON `json` and the binary buffer `bin`: the JSON chunk padded
/// with spaces, the `BIN` chunk (written when `bin` is `Some`, even empty) padded with zeros.
pub fn glb_bytes(json: &[u8], bin: Option<&[u8]>) -> Result<Vec<u8>, GlbTooLarge> {
    let json_padded = json.len().next_multiple_of(4);
    let bin_padded = bin.map(|b| b.len().next_multiple_of(4));
    let total = HEADER + 8 + json_padded + bin_padded.map_or(0, |n| 8 + n);
    let total_u32 = u32::try_from(total).map_err(|_| GlbTooLarge { bytes: total })?;
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&total_u32.to_le_bytes());
    out.extend_from_slice(&(json_padded as u32).to_le_bytes());
    out.extend_from_slice(&CHUNK_JSON);
    out.extend_from_slice(json);
    out.resize(out.len() + json_padded - json.len(), b' ');
    if let (Some(bin), Some(padded)) = (bin, bin_padded) {
        out.extend_from_slice(&(padded as u32).to_le_bytes());
        out.extend_from_slice(&CHUNK_BIN);
        out.extend_from_slice(bin);
        out.resize(out.len() + padded - bin.len(), 0);
    }
    Ok(out)
}

/// Reads a little-endian `u32` at byte `at`.
fn u32_at(data: &[u8], at: usize) -> Option<u32> {
    let bytes: [u8; 4] = data.get(at..at.checked_add(4)?)?.try_into().ok()?;
    Some(u32::from_le_bytes(bytes))
}

/// Splits a GLB container into its JSON chunk and its optional `BIN` chunk (the first of each;
/// a chunk of another type before the JSON chunk is an error). Bytes past the header's total
/// length are ignored. The error says what is wrong, for the reader's parse error.
pub fn split_glb(data: &[u8]) -> Result<(&[u8], Option<&[u8]>), String> {
    let version = u32_at(data, 4).ok_or("truncated GLB header")?;
    if version != VERSION {
        return Err(format!("GLB version {version} is not supported (only 2)"));
    }
    let total = u32_at(data, 8).ok_or("truncated GLB header")? as usize;
    if total > data.len() {
        return Err(format!(
            "truncated GLB: the header announces {total} bytes, the file has {}",
            data.len()
        ));
    }
    if total < HEADER {
        return Err(format!("GLB header announces {total} bytes, less than the header itself"));
    }
    let data = &data[..total];
    let mut at = HEADER;
    let mut json_chunk = None;
    let mut bin = None;
    while at < data.len() {
        let len = u32_at(data, at).ok_or("truncated GLB chunk header")? as usize;
        let ty = data.get(at + 4..at + 8).ok_or("truncated GLB chunk header")?;
        let body_start = at + 8;
        let body_end = body_start
            .checked_add(len)
            .filter(|&e| e <= data.len())
            .ok_or("truncated GLB chunk")?;
        let body = &data[body_start..body_end];
        match ty {
            b"JSON" if json_chunk.is_none() => json_chunk = Some(body),
            b"BIN\0" if bin.is_none() => bin = Some(body),
            _ if json_chunk.is_none() => return Err("the first GLB chunk is not JSON".into()),
            _ => {} // unknown chunks are skipped, as the specification requires
        }
        at = body_end;
    }
    Ok((json_chunk.ok_or("the GLB has no JSON chunk")?, bin))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn container_is_aligned_and_padded() {
        let json = br#"{"asset":{"version":"2.0"}}"#;
        let bytes = glb_bytes(json, Some(&[1, 2, 3, 4, 5])).unwrap();
        assert_eq!(&bytes[0..4], b"glTF");
        assert_eq!(u32::from_le_bytes(bytes[4..8].try_into().unwrap()), 2);
        assert_eq!(u32::from_le_bytes(bytes[8..12].try_into().unwrap()) as usize, bytes.len());
        let json_len = u32::from_le_bytes(bytes[12..16].try_into().unwrap()) as usize;
        assert_eq!(json_len, 28);
        assert_eq!(&bytes[16..20], b"JSON");
        let json_end = 20 + json_len;
        assert_eq!(&bytes[20..json_end], b"{\"asset\":{\"version\":\"2.0\"}} ");
        let bin_len = u32::from_le_bytes(bytes[json_end..json_end + 4].try_into().unwrap()) as usize;
        assert_eq!(bin_len, 8);
        assert_eq!(&bytes[json_end + 4..json_end + 8], b"BIN\0");
        assert_eq!(&bytes[json_end + 8..], &[1, 2, 3, 4, 5, 0, 0, 0]);
        assert_eq!(bytes.len() % 4, 0);
        // No BIN chunk without a buffer; an empty buffer still gets its (empty) chunk.
        assert_eq!(glb_bytes(json, None).unwrap().len(), 12 + 8 + 28);
        assert_eq!(glb_bytes(json, Some(&[])).unwrap().len(), 12 + 8 + 28 + 8);
    }

    #[test]
    fn split_reads_back_what_was_packed() {
        let json = br#"{"a":1}"#;
        let bytes = glb_bytes(json, Some(b"xyz")).unwrap();
        assert!(is_glb(&bytes));
        let (j, bin) = split_glb(&bytes).unwrap();
        assert_eq!(j, b"{\"a\":1} ");
        assert_eq!(bin, Some(&b"xyz\0"[..]));
        let without = glb_bytes(json, None).unwrap();
        assert_eq!(split_glb(&without).unwrap().1, None);
    }

    #[test]
    fn hostile_containers_are_errors() {
        let good = glb_bytes(br#"{"a":1}"#, Some(b"xyz")).unwrap();
        for cut in 0..good.len() {
            assert!(split_glb(&good[..cut]).is_err(), "cut at {cut}");
        }
        let mut v1 = good.clone();
        v1[4] = 1;
        assert!(split_glb(&v1).unwrap_err().contains("version 1"));
        let mut short = good.clone();
        short[8..12].copy_from_slice(&3u32.to_le_bytes());
        assert!(split_glb(&short).unwrap_err().contains("less than the header"));
        let mut huge_chunk = good.clone();
        huge_chunk[12..16].copy_from_slice(&u32::MAX.to_le_bytes());
        assert_eq!(split_glb(&huge_chunk).unwrap_err(), "truncated GLB chunk");
        let mut unknown_first = good.clone();
        unknown_first[16..20].copy_from_slice(b"XTRA");
        assert_eq!(split_glb(&unknown_first).unwrap_err(), "the first GLB chunk is not JSON");
    }
}
