#![no_main]
//! libFuzzer driver of the `split` target (its body: `harness::split`).
libfuzzer_sys::fuzz_target!(|data: &[u8]| cfra_fuzz::run("split", data));
