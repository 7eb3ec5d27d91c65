//! A take as a glTF animation: the cache's `.glb` with one animation whose sampler drives the
//! mesh node's morph `weights`.
//!
//! The document and the buffer are the cache's, unchanged, with appended: two buffer views and
//! accessors (`FLOAT` `SCALAR`): the `#F` key times in seconds (with `min`/`max`, as glTF
//! requires of animation inputs) and the `#F × #T` weights (frame-major: the `#T` target
//! weights of frame 0, then frame 1, …, glTF's layout for a `weights` channel), then
//! `animations = [{name, samplers: [{input, output, interpolation: "LINEAR"}], channels:
//! [{sampler: 0, target: {node, path: "weights"}}]}]` on the node that instances mesh 0.
//! Existing animations are replaced.

use serde_json::{json, Value};

use crate::mesh::io::glb::{glb_bytes, split_glb};

/// Why the glb could not be animated (the caller names the file).
pub type GlbTakeError = String;

/// `glb` (a cache's glb, `#T` morph targets) with the animation of `times` (seconds, `#F`) and
/// `weights` (`#F` rows of `#T`), named `name`.
pub fn animate_glb(glb: &[u8], name: &str, times: &[f32], weights: &[Vec<f32>]) -> Result<Vec<u8>, GlbTakeError> {
    let (json_chunk, bin) = split_glb(glb)?;
    let mut doc: Value = serde_json::from_slice(json_chunk).map_err(|e| format!("its JSON is not valid: {e}"))?;
    let n_targets = doc
        .pointer("/meshes/0/primitives/0/targets")
        .and_then(Value::as_array)
        .map(Vec::len)
        .ok_or("it has no morph targets (meshes[0].primitives[0].targets)")?;
    let node = doc
        .get("nodes")
        .and_then(Value::as_array)
        .and_then(|nodes| nodes.iter().position(|n| n.get("mesh").and_then(Value::as_u64) == Some(0)))
        .ok_or("no node instances mesh 0")?;
    if let Some(bad) = weights.iter().position(|w| w.len() != n_targets) {
        return Err(format!(
            "frame {bad} has {} weights for {n_targets} morph targets",
            weights[bad].len()
        ));
    }
    if times.is_empty() || times.len() != weights.len() {
        return Err(format!("{} times for {} frames", times.len(), weights.len()));
    }

    let mut bin: Vec<u8> = bin.map(<[u8]>::to_vec).unwrap_or_default();
    let mut append = |bytes: &[u8]| -> (usize, usize) {
        while !bin.len().is_multiple_of(4) {
            bin.push(0);
        }
        let at = bin.len();
        bin.extend_from_slice(bytes);
        (at, bytes.len())
    };
    let (t_at, t_len) = append(bytemuck::cast_slice(times));
    let flat: Vec<f32> = weights.iter().flatten().copied().collect();
    let (w_at, w_len) = append(bytemuck::cast_slice(&flat));
    while !bin.len().is_multiple_of(4) {
        bin.push(0);
    }

    let obj = doc.as_object_mut().ok_or("its JSON is not an object")?;
    let views = obj.entry("bufferViews").or_insert_with(|| json!([]));
    let views = views.as_array_mut().ok_or("bufferViews is not an array")?;
    let t_view = views.len();
    views.push(json!({"buffer": 0, "byteOffset": t_at, "byteLength": t_len, "name": "take times"}));
    views.push(json!({"buffer": 0, "byteOffset": w_at, "byteLength": w_len, "name": "take weights"}));
    let accessors = obj.entry("accessors").or_insert_with(|| json!([]));
    let accessors = accessors.as_array_mut().ok_or("accessors is not an array")?;
    let t_acc = accessors.len();
    accessors.push(json!({
        "bufferView": t_view, "componentType": 5126, "count": times.len(), "type": "SCALAR",
        "min": [times[0]], "max": [times[times.len() - 1]],
    }));
    accessors.push(json!({
        "bufferView": t_view + 1, "componentType": 5126, "count": flat.len(), "type": "SCALAR",
    }));
    let buffers = obj.entry("buffers").or_insert_with(|| json!([{}]));
    let buffer = buffers
        .as_array_mut()
        .and_then(|b| b.first_mut())
        .and_then(Value::as_object_mut)
        .ok_or("buffers[0] is not an object")?;
    if buffer.contains_key("uri") {
        return Err("its buffer 0 is an external file, not the GLB's BIN chunk".into());
    }
    buffer.insert("byteLength".into(), json!(bin.len()));
    obj.insert(
        "animations".into(),
        json!([{
            "name": name,
            "samplers": [{"input": t_acc, "output": t_acc + 1, "interpolation": "LINEAR"}],
            "channels": [{"sampler": 0, "target": {"node": node, "path": "weights"}}],
        }]),
    );
    let json = serde_json::to_vec(&doc).map_err(|e| e.to_string())?;
    glb_bytes(&json, Some(&bin)).map_err(|e| format!("the animated glb would be {} bytes, over GLB's 4 GiB", e.bytes))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tiny_glb() -> Vec<u8> {
        let doc = json!({
            "asset": {"version": "2.0"},
            "buffers": [{"byteLength": 4}],
            "meshes": [{"primitives": [{"attributes": {}, "targets": [{}, {}]}]}],
            "nodes": [{"name": "other"}, {"mesh": 0}],
        });
        glb_bytes(&serde_json::to_vec(&doc).unwrap(), Some(&[1, 2, 3, 4])).unwrap()
    }

    #[test]
    fn the_animation_samples_the_weights_of_the_mesh_node() {
        let out = animate_glb(&tiny_glb(), "t", &[0.0, 0.5], &[vec![0.0, 1.0], vec![0.25, 0.5]]).unwrap();
        let (j, bin) = split_glb(&out).unwrap();
        let doc: Value = serde_json::from_slice(j).unwrap();
        let bin = bin.unwrap();
        assert_eq!(&bin[..4], &[1, 2, 3, 4], "the cache's buffer is kept");
        assert_eq!(doc["buffers"][0]["byteLength"], json!(bin.len()));
        assert_eq!(doc["animations"][0]["channels"][0]["target"], json!({"node": 1, "path": "weights"}));
        let out_acc = &doc["accessors"][1];
        assert_eq!(out_acc["count"], json!(4));
        let view = &doc["bufferViews"][1];
        let at = view["byteOffset"].as_u64().unwrap() as usize;
        let w: Vec<f32> = bin[at..at + 16]
            .chunks(4)
            .map(|c| f32::from_le_bytes(c.try_into().unwrap()))
            .collect();
        assert_eq!(w, [0.0, 1.0, 0.25, 0.5]);
        assert_eq!(doc["accessors"][0]["max"], json!([0.5]));
    }

    #[test]
    fn wrong_weight_counts_are_refused() {
        let e = animate_glb(&tiny_glb(), "t", &[0.0], &[vec![1.0]]).unwrap_err();
        assert!(e.contains("1 weights for 2 morph targets"), "{e}");
        assert!(animate_glb(b"junk", "t", &[0.0], &[vec![1.0, 0.0]]).is_err());
    }
}
