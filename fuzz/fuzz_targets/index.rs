#![no_main]
//! libFuzzer driver of the `index` target (its body: `harness::index`).
libfuzzer_sys::fuzz_target!(|data: &[u8]| cfra_fuzz::run("index", data));
