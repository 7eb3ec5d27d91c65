//! Fuzz target `take`: see `rigsynth::parsers`.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rigsynth::parsers::Parser;

fuzz_target!(|data: &[u8]| {
    let _ = Parser::named("take").expect("a parser").parse(data);
});
