//! `cfra export` (`src/onnx/`, each network's `export`): every architecture's ONNX file passes
//! `onnx.checker.check_model` and gives, in onnxruntime on the CPU, the maps cfra's own kernels give
//! (largest absolute difference at most 1e-4) on real pictures (`cornell-80` views made by cfra's
//! pipeline, two a batch, so the dynamic batch is used): CFRA in all four variants, both FR layouts,
//! both presets and every input; GR-ConvNet, GG-CNN and GG-CNN2 for every input; a cfra run and the
//! published GR-ConvNet weights through the command line. The published weights exported and run in
//! onnxruntime keep their authors' 65 of 80 decisions image for image. Skips without python3 with onnx
//! and onnxruntime (CI has them: python/requirements-ci.txt).

mod common;

use candle_core::{Device, Tensor};
use cfra::dataset::{Dataset, FormatChoice};
use cfra::input::{Input, Normalisation};
use cfra::model::{Arch, CfraSettings, FrLayout, GraspNet, NetworkSettings, Variant};
use cfra::pipeline::{load_example, Example, ViewSettings};
use cfra::protocol::Protocol;
use common::*;
use std::path::{Path, PathBuf};

/// cornell-80's views at `size` through the pipeline: the first `n` samples.
fn views(dataset: &Dataset, input: Input, size: usize, n: usize) -> Vec<Example> {
    let policy = ViewSettings {
        protocol: Protocol::GrConvNet,
        input_size: size,
        augment: false,
        normalisation: Normalisation::SharedMean,
        target_width: cfra::input::WIDTH_SCALE,
        window: cfra::input::CORNELL_CROP,
    };
    dataset.samples[..n]
        .iter()
        .map(|s| load_example(dataset, s, input, &policy, None).unwrap())
        .collect()
}

fn write_x(path: &Path, examples: &[Example], channels: usize) -> Tensor {
    let (x, _) = cfra::predictor::batch_tensors(examples, channels, &Device::Cpu).unwrap();
    let data = x.flatten_all().unwrap().to_vec1::<f32>().unwrap();
    cfra::npz::write_npz(path, &[("x", x.dims(), &data)]).unwrap();
    x
}

/// A network of these settings with non-trivial batch-norm statistics (seeded), so that exporting
/// the running mean and variance is tested too.
fn built(settings: &NetworkSettings, seed: u64) -> Box<dyn GraspNet> {
    let (net, varmap) = settings.build(seed, &Device::Cpu).unwrap();
    let mut rng = cfra::rng::Rng::new(seed ^ 0x5eed);
    for (name, var) in varmap.data().lock().unwrap().iter() {
        let n = var.elem_count();
        let values: Vec<f32> = if name.ends_with("running_var") {
            (0..n).map(|_| rng.uniform(0.5, 1.5) as f32).collect()
        } else if name.ends_with("running_mean") {
            (0..n).map(|_| rng.uniform(-0.2, 0.2) as f32).collect()
        } else {
            continue;
        };
        var.set(&Tensor::from_vec(values, var.dims(), &Device::Cpu).unwrap())
            .unwrap();
    }
    net
}

/// One network to check: its file, its input and cfra's own maps of it.
struct Job {
    what: String,
    model: PathBuf,
    x: PathBuf,
    out: PathBuf,
    ours: Vec<f32>,
}

/// Runs tools/onnx/run.py on the jobs and checks each file's maps against cfra's.
fn check_in_onnxruntime(dir: &Path, jobs: &[Job]) {
    let list: Vec<serde_json::Value> = jobs
        .iter()
        .map(|j| serde_json::json!({"model": j.model, "x": j.x, "out": j.out}))
        .collect();
    let file = dir.join("jobs.json");
    std::fs::write(&file, serde_json::to_string(&list).unwrap()).unwrap();
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tools/onnx/run.py");
    let o = std::process::Command::new("python3")
        .arg(script)
        .arg(&file)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for job in jobs {
        let theirs = &cfra::npz::read_npz(&job.out).unwrap()["y"].data;
        assert_eq!(theirs.len(), job.ours.len(), "{}", job.what);
        let worst = job
            .ours
            .iter()
            .zip(theirs)
            .map(|(a, b)| (f64::from(*a) - b).abs())
            .fold(0.0, f64::max);
        assert!(worst <= 1e-4, "{}: maps differ by {worst}", job.what);
    }
}

fn job(dir: &Path, what: String, net: &dyn GraspNet, x_file: &Path, x: &Tensor) -> Job {
    let model = dir.join(format!("{what}.onnx"));
    let bytes = cfra::model::export::onnx_bytes(net, &[]).unwrap();
    std::fs::write(&model, bytes).unwrap();
    let ours = net.infer_maps(x).unwrap();
    Job {
        out: dir.join(format!("{what}.out.npz")),
        model,
        x: x_file.to_path_buf(),
        ours: ours.flatten_all().unwrap().to_vec1().unwrap(),
        what,
    }
}

#[test]
fn every_architecture_exports_and_runs_in_onnxruntime_as_in_cfra() {
    let Some(data) = shared_dataset("cornell-80") else {
        return;
    };
    if !python_has("onnx, onnxruntime, numpy") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let dataset = Dataset::open(&data, FormatChoice::Auto).unwrap();
    let mut jobs = Vec::new();
    let mut inputs = std::collections::HashMap::new(); // by (input name, size)
    let mut x_of = |input: Input, size: usize| {
        inputs
            .entry((input.name(), size))
            .or_insert_with(|| {
                let path = dir.path().join(format!("x-{input}-{size}.npz"));
                let x = write_x(&path, &views(&dataset, input, size, 2), input.channels());
                (path, x)
            })
            .clone()
    };
    let mut seed = 0;
    for preset in [CfraSettings::tiny(), CfraSettings::paper()] {
        for fr in [FrLayout::Eq5, FrLayout::SeparablePair] {
            for variant in Variant::ALL {
                for input in [Input::Rgb, Input::Depth, Input::Rgbd] {
                    let config = CfraSettings {
                        fr,
                        ..preset.clone()
                    };
                    let settings = NetworkSettings {
                        arch: Arch::Cfra,
                        config,
                        variant,
                        input,
                        channel_size: None,
                        dropout: None,
                    };
                    seed += 1;
                    let net = built(&settings, seed);
                    let (path, x) = x_of(input, preset.input_size);
                    let what = format!(
                        "cfra-{}-{}-{}-{input}",
                        preset.preset,
                        fr.name(),
                        variant.name()
                    );
                    jobs.push(job(dir.path(), what, net.as_ref(), &path, &x));
                }
            }
        }
    }
    for (arch, size) in [
        (Arch::GrConvNet, 224),
        (Arch::GgCnn, 300),
        (Arch::GgCnn2, 300),
    ] {
        for input in [Input::Rgb, Input::Depth, Input::Rgbd] {
            let mut config = CfraSettings::paper();
            config.input_size = size;
            let settings = NetworkSettings {
                arch,
                config,
                variant: Variant::Full,
                input,
                channel_size: None,
                dropout: None,
            };
            seed += 1;
            let net = built(&settings, seed);
            let (path, x) = x_of(input, size);
            let what = format!("{}-{input}", arch.name());
            jobs.push(job(dir.path(), what, net.as_ref(), &path, &x));
        }
    }
    check_in_onnxruntime(dir.path(), &jobs);
}

#[test]
fn exported_published_weights_keep_their_authors_decisions_and_a_run_exports_from_the_cli() {
    let Some(data) = shared_dataset("cornell-80") else {
        return;
    };
    let Some(models) = shared_dataset("../models/grconvnet3-cornell-rgbd-ch16") else {
        return;
    };
    if !python_has("onnx, onnxruntime, numpy") {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let weights = models.join("epoch_30_iou_0.97");
    let file = dir.path().join("grconvnet.onnx");
    let o = cfra(&[
        "export",
        "--model",
        weights.to_str().unwrap(),
        "-o",
        file.to_str().unwrap(),
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(
        (v["arch"].as_str(), v["input_size"].as_u64()),
        (Some("grconvnet"), Some(224))
    );
    // An existing file is kept unless --overwrite.
    let again = cfra(&[
        "export",
        "--model",
        weights.to_str().unwrap(),
        "-o",
        file.to_str().unwrap(),
    ]);
    assert_eq!(again.status.code(), Some(1), "{}", stderr(&again));

    let dataset = Dataset::open(&data, FormatChoice::Auto).unwrap();
    let examples = views(&dataset, Input::Rgbd, 224, dataset.samples.len());
    let x_file = dir.path().join("x.npz");
    let x = write_x(&x_file, &examples, 4);
    let loaded = cfra::loader::load(&weights, &Default::default(), &Device::Cpu).unwrap();
    let mut jobs = vec![Job {
        what: "published grconvnet".into(),
        model: file,
        x: x_file,
        out: dir.path().join("out.npz"),
        ours: loaded
            .net
            .infer_maps(&x)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap(),
    }];

    // A cfra run, exported by the command line.
    let (ds, split) = synth_with_split(dir.path(), 8, &[]);
    let run = dir.path().join("run");
    let o = train(&ds, &split, &run, &["--epochs", "1", "--input", "rgbd"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let run_file = dir.path().join("run.onnx");
    let o = cfra(&[
        "export",
        "--model",
        run.to_str().unwrap(),
        "-o",
        run_file.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let tiny = cfra::loader::load(&run, &Default::default(), &Device::Cpu).unwrap();
    let size = tiny.net.input_size();
    let tiny_x_file = dir.path().join("tiny-x.npz");
    let tiny_x = write_x(&tiny_x_file, &views(&dataset, Input::Rgbd, size, 2), 4);
    jobs.push(Job {
        what: "a cfra run".into(),
        model: run_file,
        x: tiny_x_file,
        out: dir.path().join("tiny-out.npz"),
        ours: tiny
            .net
            .infer_maps(&tiny_x)
            .unwrap()
            .flatten_all()
            .unwrap()
            .to_vec1()
            .unwrap(),
    });
    check_in_onnxruntime(dir.path(), &jobs);

    // onnxruntime's maps, decoded and scored as `cfra eval --model` scores the network's.
    let y = &cfra::npz::read_npz(&jobs[0].out).unwrap()["y"];
    let values: Vec<f32> = y.data.iter().map(|&v| v as f32).collect();
    let maps = Tensor::from_vec(values, y.shape.as_slice(), &Device::Cpu).unwrap();
    let protocol = Protocol::GrConvNet;
    let params = cfra::eval::EvalSettings::new(protocol).metric;
    let decisions: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(models.join("reference-decisions.json")).unwrap(),
    )
    .unwrap();
    let mut agree = (0, 0);
    for (i, example) in examples.iter().enumerate() {
        let m = cfra::predictor::maps_of(&maps, i).unwrap();
        let rects = cfra::decode::decode_rects(&m, &protocol.decode(), params.top_k);
        let truths = cfra::eval::resized_truths(dataset.format, protocol, &example.truths);
        let result = cfra::metric::score_image(&example.id, &rects, &truths, &params);
        let theirs = decisions["per_image"][&example.id]["success"]
            .as_bool()
            .unwrap();
        assert_eq!(result.success, theirs, "{}", example.id);
        agree.0 += result.success as usize;
        agree.1 += 1;
    }
    assert_eq!(agree, (65, 80));
}
