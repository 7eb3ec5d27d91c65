//! Fuzz target `config_toml`: see `rigsynth::parsers`.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rigsynth::parsers::Parser;

fuzz_target!(|data: &[u8]| {
    let _ = Parser::named("config_toml").expect("a parser").parse(data);
});
