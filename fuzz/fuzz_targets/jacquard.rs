#![no_main]
//! libFuzzer driver of the `jacquard` target (its body: `harness::jacquard`).
libfuzzer_sys::fuzz_target!(|data: &[u8]| cfra_fuzz::run("jacquard", data));
