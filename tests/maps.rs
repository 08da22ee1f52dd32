//! `cfra maps`: a network's raw maps of a prepared input, as the library's predictor computes them,
//! and refusals of inputs the network cannot take.

mod common;

use common::*;

#[test]
fn maps_of_a_prepared_input_are_the_networks_and_bad_inputs_are_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (ds, split) = synth_with_split(dir.path(), 8, &[]);
    let run = dir.path().join("run");
    let o = train(&ds, &split, &run, &["--input-size", "32", "--epochs", "1"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let values: Vec<f32> = (0..2 * 3 * 32 * 32)
        .map(|i| (i % 17) as f32 / 8.0 - 1.0)
        .collect();
    let x = dir.path().join("x.npz");
    cfra::npz::write_npz(&x, &[("x", &[2, 3, 32, 32], &values)]).unwrap();
    let y = dir.path().join("y.npz");
    let maps = |x: &std::path::Path| {
        cfra(&[
            "maps",
            "--model",
            run.to_str().unwrap(),
            x.to_str().unwrap(),
            "-o",
            y.to_str().unwrap(),
            "--overwrite",
        ])
    };
    let o = maps(&x);
    assert!(o.status.success(), "{}", stderr(&o));
    let got = &cfra::npz::read_npz(&y).unwrap()["y"];
    assert_eq!(got.shape, [2, 4, 32, 32]);
    // The same as the library's network on the same tensor.
    let dev = candle_core::Device::Cpu;
    let (net, _, _) = cfra::loader::checkpoint::load_model(&run, &dev).unwrap();
    let t = candle_core::Tensor::from_vec(values, (2, 3, 32, 32), &dev).unwrap();
    let want = net.infer_maps(&t).unwrap().flatten_all().unwrap();
    let want = want.to_vec1::<f32>().unwrap();
    assert!(got
        .data
        .iter()
        .zip(&want)
        .all(|(a, b)| (*a as f32 - b).abs() < 1e-6));
    // Another size or channel count, and a file without `x`.
    cfra::npz::write_npz(&x, &[("x", &[1, 4, 32, 32], &[0.0; 4 * 32 * 32])]).unwrap();
    let o = maps(&x);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("(batch, 3, 32, 32)"), "{}", stderr(&o));
    cfra::npz::write_npz(&x, &[("q", &[2], &[0.0, 1.0])]).unwrap();
    let o = maps(&x);
    assert!(stderr(&o).contains("no array `x`"), "{}", stderr(&o));
}
