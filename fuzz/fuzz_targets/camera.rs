#![no_main]
//! libFuzzer driver of the `camera` target (its body: `harness::camera`).
libfuzzer_sys::fuzz_target!(|data: &[u8]| cfra_fuzz::run("camera", data));
