//! GR-ConvNet on its authors' published Cornell RGB-D weights (`../shared/models`, imported with
//! `cfra import`): the input the compat pipeline builds for a `cornell-80` sample (label-centred 224 crop,
//! depth minus its mean clipped to [-1, 1], RGB / 255 minus one mean over the three planes, channels in
//! the authors' order depth, R, G, B) gives the raw maps their own code gives (`reference-maps/`, within
//! 1e-4), and the crop is theirs (`reference-decisions.json`).

mod common;

use candle_core::{DType, Device, Tensor};
use cfra::dataset::{Dataset, FormatChoice};
use cfra::input::{Input, Normalisation};
use cfra::model::grconvnet::GrConvNet;
use cfra::pipeline::{load_example, ViewSettings};
use cfra::protocol::Protocol;
use common::*;

/// The shared model folder, `cornell-80`, and the network built from the imported weights.
struct Published {
    models: std::path::PathBuf,
    dataset: Dataset,
    net: GrConvNet,
    /// `reference-decisions.json`.
    decisions: serde_json::Value,
    /// The authors' compat input: label-centred 224 crop, one RGB mean.
    policy: ViewSettings,
}

fn published() -> Option<Published> {
    let models = shared_dataset("../models/grconvnet3-cornell-rgbd-ch16")?;
    let data = shared_dataset("cornell-80")?;
    let dir = tempfile::tempdir().unwrap();
    let weights = dir.path().join("gr.safetensors");
    let file = cfra::torch_file::read(&models.join("epoch_30_iou_0.97")).unwrap();
    cfra::torch_file::write_safetensors(&weights, &file).unwrap();
    let dev = Device::Cpu;
    let tensors = candle_core::safetensors::load(&weights, &dev).unwrap();
    let vb = candle_nn::VarBuilder::from_tensors(tensors, DType::F32, &dev);
    let net = GrConvNet::new(GrConvNet::config_of(&vb).unwrap(), vb).unwrap();
    let decisions = serde_json::from_str(
        &std::fs::read_to_string(models.join("reference-decisions.json")).unwrap(),
    )
    .unwrap();
    let policy = ViewSettings {
        protocol: Protocol::GrConvNet,
        input_size: 224,
        augment: false,
        normalisation: Normalisation::SharedMean,
        target_width: cfra::input::WIDTH_SCALE,
        window: cfra::input::CORNELL_CROP,
    };
    Some(Published {
        models,
        dataset: Dataset::open(&data, FormatChoice::Auto).unwrap(),
        net,
        decisions,
        policy,
    })
}

#[test]
fn published_weights_give_the_authors_raw_maps() {
    let Some(Published {
        models,
        dataset,
        net,
        decisions,
        policy,
    }) = published()
    else {
        return;
    };
    let dev = Device::Cpu;
    assert_eq!(
        (net.config.input_channels, net.config.channel_size),
        (4, 16)
    );

    let mut compared = 0;
    for entry in std::fs::read_dir(models.join("reference-maps")).unwrap() {
        let path = entry.unwrap().path();
        let id = path.file_stem().unwrap().to_string_lossy().into_owned();
        let sample = dataset.sample(&id).unwrap();
        let ex = load_example(&dataset, sample, Input::Rgbd, &policy, None).unwrap();
        // The crop: a 224 window whose top-left is the reference's crop offset.
        let reference = &decisions["per_image"][&id];
        // The view's centre is that of the crop's pixel grid: first pixel = centre - (side / 2 - 0.5).
        let left = ex.view.cx - (ex.view.side / 2.0 - 0.5);
        let top = ex.view.cy - (ex.view.side / 2.0 - 0.5);
        assert_eq!(left, reference["crop_left"].as_f64().unwrap(), "{id}");
        assert_eq!(top, reference["crop_top"].as_f64().unwrap(), "{id}");
        // Our planes are R, G, B, depth; the authors' network takes depth first.
        let plane = 224 * 224;
        let mut x = ex.input[3 * plane..].to_vec();
        x.extend_from_slice(&ex.input[..3 * plane]);
        let x = Tensor::from_vec(x, (1, 4, 224, 224), &dev).unwrap();
        let y = net.forward(&x).unwrap();
        let expected = cfra::npz::read_npz(&path).unwrap();
        for (k, name) in ["q", "cos", "sin", "width"].iter().enumerate() {
            let ours = y
                .get(0)
                .unwrap()
                .get(k)
                .unwrap()
                .flatten_all()
                .unwrap()
                .to_vec1::<f32>()
                .unwrap();
            let theirs = &expected[*name].data;
            assert_eq!(ours.len(), theirs.len());
            let worst = ours
                .iter()
                .zip(theirs)
                .map(|(a, b)| (*a as f64 - b).abs())
                .fold(0.0, f64::max);
            assert!(worst <= 1e-4, "{id} {name}: maps differ by {worst}");
        }
        compared += 1;
    }
    assert_eq!(compared, 6);
}

/// `cfra eval --model <the published weights> --arch grconvnet --input rgbd --dataset cornell-80 --json`
/// with `extra` flags, and its JSON; None without `../shared`.
fn eval_published(extra: &[&str]) -> Option<serde_json::Value> {
    let models = shared_dataset("../models/grconvnet3-cornell-rgbd-ch16")?;
    let data = shared_dataset("cornell-80")?;
    let weights = models.join("epoch_30_iou_0.97");
    let mut args = vec![
        "eval",
        "--model",
        weights.to_str().unwrap(),
        "--arch",
        "grconvnet",
        "--input",
        "rgbd",
        "--dataset",
        data.to_str().unwrap(),
        "--json",
    ];
    args.extend_from_slice(extra);
    let out = cfra(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    Some(serde_json::from_str(&stdout(&out)).unwrap())
}

/// The authors' own evaluation's decision of each cornell-80 image (`reference-decisions.json`).
fn reference_success(id: &str) -> bool {
    let models = shared_dataset("../models/grconvnet3-cornell-rgbd-ch16").unwrap();
    let decisions: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(models.join("reference-decisions.json")).unwrap(),
    )
    .unwrap();
    decisions["per_image"][id]["success"].as_bool().unwrap()
}

/// `cfra eval --model <the PyTorch file> --arch grconvnet --dataset cornell-80 --input rgbd`: every sample
/// decoded and scored under `grconvnet` is decided as the authors' evaluation decides it
/// (`reference-decisions.json`: 65 of 80).
#[test]
fn published_weights_decide_every_cornell_80_image_as_their_authors() {
    let dir = tempfile::tempdir().unwrap();
    let per_image = dir.path().join("per-image.csv");
    let Some(report) = eval_published(&["--per-image", per_image.to_str().unwrap()]) else {
        return;
    };
    assert_eq!(
        (report["images"].as_u64(), report["correct"].as_u64()),
        (Some(80), Some(65))
    );
    let rows = read_csv(&per_image);
    assert_eq!(rows.len(), 80);
    for row in rows {
        assert_eq!(row[1] == "true", reference_success(&row[0]), "{}", row[0]);
    }
}

/// The same weights under every protocol in one pass a view (`eval --protocol all`): the grconvnet
/// decisions, made in the pass the label-centred protocols share, are still the authors' (65 of 80);
/// strict, from its own label-free pass, scores as `--protocol strict` alone.
#[test]
fn published_weights_under_every_protocol_keep_the_authors_decisions() {
    let dir = tempfile::tempdir().unwrap();
    let per_image = dir.path().join("per-image.csv");
    let all = eval_published(&[
        "--protocol",
        "all",
        "--per-image",
        per_image.to_str().unwrap(),
    ]);
    let Some(all) = all else {
        return;
    };
    let reports = all["reports"].as_array().unwrap();
    assert_eq!(reports.len(), 6);
    assert_eq!(reports[0]["correct"].as_u64(), Some(65));
    let rows = read_csv(&per_image);
    assert_eq!(rows.len(), 6 * 80);
    for row in rows.iter().filter(|r| r[1] == "grconvnet") {
        assert_eq!(row[2] == "true", reference_success(&row[0]), "{}", row[0]);
    }
    let strict = eval_published(&["--protocol", "strict"]).unwrap();
    assert_eq!(reports[5]["protocol"], "strict");
    assert_eq!(reports[5]["correct"], strict["correct"]);
    assert_eq!(reports[5]["sweep"], strict["sweep"]);
}

/// The same weights through `visualize` and `predict`: the panels carry eval's decisions, and a lone
/// picture gets a grasp in its own pixels.
#[test]
fn published_weights_draw_and_predict_through_the_same_predictor() {
    let (Some(models), Some(data)) = (
        shared_dataset("../models/grconvnet3-cornell-rgbd-ch16"),
        shared_dataset("cornell-80"),
    ) else {
        return;
    };
    let weights = models.join("epoch_30_iou_0.97");
    let dir = tempfile::tempdir().unwrap();
    // A CFRA run beside the published weights: `--arch auto` tells them apart (a sidecar, or weights
    // recognised by their names), and the comparison has a column of rows per network.
    let split = dir.path().join("split.json");
    let run = dir.path().join("cfra");
    let ok = |out: std::process::Output| assert!(out.status.success(), "{}", stderr(&out));
    ok(cfra(&[
        "split",
        "--dataset",
        data.to_str().unwrap(),
        "--mode",
        "sequential",
        "-o",
        split.to_str().unwrap(),
    ]));
    ok(cfra(&[
        "train",
        "--dataset",
        data.to_str().unwrap(),
        "--split",
        split.to_str().unwrap(),
        "--preset",
        "tiny",
        "--input",
        "rgbd",
        "--epochs",
        "1",
        "-o",
        run.to_str().unwrap(),
    ]));
    let out_dir = dir.path().join("panels");
    let out = cfra(&[
        "visualize",
        "--dataset",
        data.to_str().unwrap(),
        "--model",
        run.to_str().unwrap(),
        weights.to_str().unwrap(),
        "--images",
        "pcd0100,pcd0101",
        "-o",
        out_dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(out_dir.join("compare.png").is_file());
    let folders: Vec<_> = std::fs::read_dir(&out_dir)
        .unwrap()
        .flatten()
        .filter(|e| e.path().join("pcd0101.png").is_file())
        .collect();
    assert_eq!(folders.len(), 2, "a folder of panels per network");
    let sample = data.join("01/pcd0100");
    let out = cfra(&[
        "predict",
        "--model",
        weights.to_str().unwrap(),
        "--arch",
        "grconvnet",
        &format!("{}r.png", sample.display()),
        "--depth",
        &format!("{}d.tiff", sample.display()),
        "--json",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let grasps: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    let first = &grasps.as_array().unwrap()[0];
    let (x, y) = (first["x"].as_f64().unwrap(), first["y"].as_f64().unwrap());
    // In the 640 x 480 picture's pixels, on the object (the label-free centred crop spans 208..432).
    assert!(
        (208.0..432.0).contains(&x) && (128.0..352.0).contains(&y),
        "{x} {y}"
    );
}
