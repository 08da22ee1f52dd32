#![no_main]
//! libFuzzer driver of the `graspnet` target (its body: `harness::graspnet`).
libfuzzer_sys::fuzz_target!(|data: &[u8]| cfra_fuzz::run("graspnet", data));
