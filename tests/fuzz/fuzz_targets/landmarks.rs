//! Fuzz target `landmarks`: see `rigsynth::parsers`.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rigsynth::parsers::Parser;

fuzz_target!(|data: &[u8]| {
    let _ = Parser::named("landmarks").expect("a parser").parse(data);
});
