#![no_main]
//! libFuzzer driver of the `vmrd` target (its body: `harness::vmrd`).
libfuzzer_sys::fuzz_target!(|data: &[u8]| cfra_fuzz::run("vmrd", data));
