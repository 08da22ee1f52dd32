#![no_main]
//! libFuzzer driver of the `images` target (its body: `harness::images`).
libfuzzer_sys::fuzz_target!(|data: &[u8]| cfra_fuzz::run("images", data));
