#![no_main]
//! libFuzzer driver of the `geometry` target (its body: `harness::geometry`).
libfuzzer_sys::fuzz_target!(|data: &[u8]| cfra_fuzz::run("geometry", data));
