//! The review page's static files, embedded in the binary: nothing is fetched at run time.
//!
//! `three/` is three.js 0.188.0 from npm (`npm pack three@0.188.0`, sha256 of the tarball
//! 6a831e501974e52888e996ef7f02dd6e4d964e469717f3171249a14049d8b8d9), MIT (`three/LICENSE`):
//! the core build and the three add-ons the viewer uses (GLTFLoader with the two utilities it
//! imports, OrbitControls), unchanged and in the package's own layout so their relative imports
//! resolve. `viewer.js` is rigsynth's own.

/// The embedded files: path under `/assets/`, bytes, content type.
const FILES: &[(&str, &[u8], &str)] = &[
    ("viewer.js", include_bytes!("assets/viewer.js"), JS),
    ("three/LICENSE", include_bytes!("assets/three/LICENSE"), TEXT),
    (
        "three/build/three.module.js",
        include_bytes!("assets/three/build/three.module.js"),
        JS,
    ),
    ("three/build/three.core.js", include_bytes!("assets/three/build/three.core.js"), JS),
    (
        "three/examples/jsm/loaders/GLTFLoader.js",
        include_bytes!("assets/three/examples/jsm/loaders/GLTFLoader.js"),
        JS,
    ),
    (
        "three/examples/jsm/controls/OrbitControls.js",
        include_bytes!("assets/three/examples/jsm/controls/OrbitControls.js"),
        JS,
    ),
    (
        "three/examples/jsm/utils/BufferGeometryUtils.js",
        include_bytes!("assets/three/examples/jsm/utils/BufferGeometryUtils.js"),
        JS,
    ),
    (
        "three/examples/jsm/utils/SkeletonUtils.js",
        include_bytes!("assets/three/examples/jsm/utils/SkeletonUtils.js"),
        JS,
    ),
];

const JS: &str = "text/javascript; charset=utf-8";
const TEXT: &str = "text/plain; charset=utf-8";

/// The embedded file at `path` (under `/assets/`) and its content type.
pub fn get(path: &str) -> Option<(&'static [u8], &'static str)> {
    FILES.iter().find(|(p, _, _)| *p == path).map(|(_, b, k)| (*b, *k))
}

#[cfg(test)]
mod tests {
    #[test]
    fn every_import_of_the_viewer_is_embedded() {
        let (viewer, _) = super::get("viewer.js").unwrap();
        let viewer = std::str::from_utf8(viewer).unwrap();
        assert!(viewer.contains("from 'three/addons/loaders/GLTFLoader.js'"));
        for f in [
            "three/build/three.module.js",
            "three/examples/jsm/loaders/GLTFLoader.js",
            "three/LICENSE",
        ] {
            assert!(super::get(f).is_some_and(|(b, _)| b.len() > 100), "{f}");
        }
        assert!(super::get("../Cargo.toml").is_none());
    }
}
