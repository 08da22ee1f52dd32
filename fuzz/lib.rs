//! The fuzz crate's library: the shared target bodies (`harness.rs`) and the context each libFuzzer
//! binary builds once (a scratch folder of its own under the system's temporary folder).

#[path = "harness.rs"]
pub mod harness;

use std::sync::OnceLock;

/// The context of this fuzzing process: scratch folder `cfra-fuzz-<pid>`, the repository's fixtures.
pub fn context() -> &'static harness::Context {
    static CONTEXT: OnceLock<harness::Context> = OnceLock::new();
    CONTEXT.get_or_init(|| {
        let scratch = std::env::temp_dir().join(format!("cfra-fuzz-{}", std::process::id()));
        std::fs::create_dir_all(&scratch).expect("scratch folder");
        let fixtures = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../fixtures");
        harness::Context::new(scratch, fixtures)
    })
}

/// Runs the target `name` on `data`.
pub fn run(name: &str, data: &[u8]) {
    let (_, body) = harness::TARGETS
        .iter()
        .find(|(n, _)| *n == name)
        .expect("a target of harness::TARGETS");
    body(context(), data);
}
