//! Fuzzes the .tem reader (and its writer, by a round trip).
#![no_main]

mod common;

libfuzzer_sys::fuzz_target!(|data: &[u8]| {
    common::read_and_round_trip(data, "tem");
});
