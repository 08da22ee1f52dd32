#![no_main]
//! libFuzzer driver of the `lists` target (its body: `harness::lists`).
libfuzzer_sys::fuzz_target!(|data: &[u8]| cfra_fuzz::run("lists", data));
