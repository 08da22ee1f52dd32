#![no_main]
//! libFuzzer driver of the `clutter` target (its body: `harness::clutter`).
libfuzzer_sys::fuzz_target!(|data: &[u8]| cfra_fuzz::run("clutter", data));
