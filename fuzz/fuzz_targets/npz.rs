#![no_main]
//! libFuzzer driver of the `npz` target (its body: `harness::npz`).
libfuzzer_sys::fuzz_target!(|data: &[u8]| cfra_fuzz::run("npz", data));
