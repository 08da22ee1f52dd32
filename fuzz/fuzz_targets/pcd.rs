#![no_main]
//! libFuzzer driver of the `pcd` target (its body: `harness::pcd`).
libfuzzer_sys::fuzz_target!(|data: &[u8]| cfra_fuzz::run("pcd", data));
