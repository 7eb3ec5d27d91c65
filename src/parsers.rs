//! Every parser a user can feed, by name, over bytes in memory: the entry points of the fuzz
//! targets (`tests/fuzz/`, cargo-fuzz) and of the seeded mutation test in the normal suite
//! (`tests/fuzz_corpus.rs`). Each returns whether the input was accepted; it must never panic,
//! hang or allocate without bound, whatever the bytes.

use std::path::Path;

/// A parser of user input.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Parser {
    /// Wavefront OBJ ([`crate::mesh::io::obj::parse_obj`]).
    Obj,
    /// Stanford PLY, ASCII ([`crate::mesh::io::ply::parse_ply`]).
    PlyAscii,
    /// Stanford PLY, binary (the same reader; its own seed corpus).
    PlyBinary,
    /// glTF JSON ([`crate::mesh::io::gltf::parse_gltf`], no folder for external buffers).
    Gltf,
    /// GLB (the same reader; its own seed corpus).
    Glb,
    /// A landmarks sidecar ([`crate::register::landmarks::parse_landmarks`]).
    Landmarks,
    /// A job sidecar ([`crate::daemon::sidecar::parse_job`]).
    JobSidecar,
    /// The daemon's TOML config ([`crate::daemon::config::WatchConfig::parse`] and `validate`).
    Config,
    /// A take, Live Link Face CSV or `rigsynth.take/1` JSON ([`crate::take::read_take`]'s
    /// parsers: [`crate::take::live_link::parse_live_link`], [`crate::take::json::parse_json_take`]).
    Take,
    /// A model file: the safetensors header, the metadata, every array, the content hash
    /// ([`crate::model::parse_model`]).
    ModelHeader,
}

impl Parser {
    /// Every parser, with the name of its fuzz target and seed folder (`tests/fuzz/seeds/<name>/`).
    pub const ALL: [(Parser, &'static str); 10] = [
        (Parser::Obj, "obj"),
        (Parser::PlyAscii, "ply_ascii"),
        (Parser::PlyBinary, "ply_binary"),
        (Parser::Gltf, "gltf"),
        (Parser::Glb, "glb"),
        (Parser::Landmarks, "landmarks"),
        (Parser::JobSidecar, "job_sidecar"),
        (Parser::Config, "config_toml"),
        (Parser::ModelHeader, "model_header"),
        (Parser::Take, "take"),
    ];

    /// The parser of fuzz target `name`.
    pub fn named(name: &str) -> Option<Parser> {
        Parser::ALL.iter().find(|(_, n)| *n == name).map(|(p, _)| *p)
    }

    /// Parses `data`: `Ok` when accepted, else the error message (which must name the file).
    pub fn parse(self, data: &[u8]) -> Result<(), String> {
        let file = Path::new("input");
        let text = || std::str::from_utf8(data).map_err(|e| format!("input: not UTF-8: {e}"));
        match self {
            Parser::Obj => crate::mesh::io::obj::parse_obj(data, file).map(drop).map_err(|e| e.to_string()),
            Parser::PlyAscii | Parser::PlyBinary => crate::mesh::io::ply::parse_ply(data, file).map(drop).map_err(|e| e.to_string()),
            Parser::Gltf | Parser::Glb => crate::mesh::io::gltf::parse_gltf(data, None, file)
                .map(drop)
                .map_err(|e| e.to_string()),
            Parser::Landmarks => crate::register::landmarks::parse_landmarks(text()?, file)
                .map(drop)
                .map_err(|e| e.to_string()),
            Parser::JobSidecar => crate::daemon::sidecar::parse_job(data, file).map(drop).map_err(|e| e.to_string()),
            Parser::Config => {
                let c = crate::daemon::config::WatchConfig::parse(text()?, file).map_err(|e| e.to_string())?;
                c.validate(file).map_err(|e| e.to_string())
            }
            Parser::ModelHeader => crate::model::parse_model(data, true, file).map(drop).map_err(|e| e.to_string()),
            Parser::Take => {
                let text = text()?;
                let parsed = if text.trim_start().starts_with('{') {
                    crate::take::json::parse_json_take(text, file)
                } else {
                    crate::take::live_link::parse_live_link(text, file, crate::take::DEFAULT_FPS)
                };
                parsed.map(drop).map_err(|e| e.to_string())
            }
        }
    }
}
