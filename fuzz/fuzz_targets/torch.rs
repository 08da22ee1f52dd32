#![no_main]
//! libFuzzer driver of the `torch` target (its body: `harness::torch`).
libfuzzer_sys::fuzz_target!(|data: &[u8]| cfra_fuzz::run("torch", data));
