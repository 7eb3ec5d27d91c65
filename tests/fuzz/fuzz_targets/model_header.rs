//! Fuzz target `model_header`: see `rigsynth::parsers`.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rigsynth::parsers::Parser;

fuzz_target!(|data: &[u8]| {
    let _ = Parser::named("model_header").expect("a parser").parse(data);
});
