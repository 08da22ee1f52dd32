#![no_main]
//! libFuzzer driver of the `config` target (its body: `harness::config`).
libfuzzer_sys::fuzz_target!(|data: &[u8]| cfra_fuzz::run("config", data));
