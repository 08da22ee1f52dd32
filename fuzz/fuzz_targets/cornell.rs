#![no_main]
//! libFuzzer driver of the `cornell` target (its body: `harness::cornell`).
libfuzzer_sys::fuzz_target!(|data: &[u8]| cfra_fuzz::run("cornell", data));
