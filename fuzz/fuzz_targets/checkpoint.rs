#![no_main]
//! libFuzzer driver of the `checkpoint` target (its body: `harness::checkpoint`).
libfuzzer_sys::fuzz_target!(|data: &[u8]| cfra_fuzz::run("checkpoint", data));
