#![no_main]
//! libFuzzer driver of the `grasp_anything` target (its body: `harness::grasp_anything`).
libfuzzer_sys::fuzz_target!(|data: &[u8]| cfra_fuzz::run("grasp_anything", data));
