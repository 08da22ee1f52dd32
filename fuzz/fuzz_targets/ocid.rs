#![no_main]
//! libFuzzer driver of the `ocid` target (its body: `harness::ocid`).
libfuzzer_sys::fuzz_target!(|data: &[u8]| cfra_fuzz::run("ocid", data));
