#![no_main]
//! libFuzzer driver of the `predictions` target (its body: `harness::predictions`).
libfuzzer_sys::fuzz_target!(|data: &[u8]| cfra_fuzz::run("predictions", data));
