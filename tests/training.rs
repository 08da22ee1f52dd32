//! Training on synthetic data through the binary: resuming gives the same weights as not stopping, a bad
//! loss stops the run and keeps the last good checkpoint, model evaluation is deterministic, prediction
//! writes maps `cfra grasps` reads, the tiny network learns a handful of samples, and `cfra dataset
//! examples` writes the batches training steps on.

mod common;

use common::*;
use std::fs;
use std::path::Path;

fn dataset(dir: &Path, images: usize) -> (String, String) {
    synth_with_split(dir, images, &["--val-fraction", "0.2"])
}

/// The training loss of each epoch in a run's log.
fn epoch_losses(run: &Path) -> Vec<f64> {
    let log = fs::read_to_string(run.join("log.csv")).unwrap();
    log.lines()
        .skip(1)
        .map(|l| l.split(',').nth(1).unwrap().parse().unwrap())
        .collect()
}

/// `cfra eval --model RUN --json` on the split's test set, as JSON.
fn eval_json(run: &Path, ds: &str, split: &str) -> serde_json::Value {
    let model = run.to_str().unwrap();
    let args = [
        "eval",
        "--model",
        model,
        "--dataset",
        ds,
        "--split",
        split,
        "--json",
    ];
    let out = cfra(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    serde_json::from_str(&stdout(&out)).unwrap()
}

fn tensors(path: &Path) -> Vec<(String, Vec<f32>)> {
    let map = candle_core::safetensors::load(path, &candle_core::Device::Cpu).unwrap();
    let mut v: Vec<(String, Vec<f32>)> = map
        .into_iter()
        .map(|(k, t)| (k, t.flatten_all().unwrap().to_vec1().unwrap()))
        .collect();
    v.sort_by(|a, b| a.0.cmp(&b.0));
    v
}

#[test]
fn resumed_run_ends_with_the_same_weights() {
    let dir = tempfile::tempdir().unwrap();
    let (ds, split) = dataset(dir.path(), 12);
    let straight = dir.path().join("straight");
    let out = train(&ds, &split, &straight, &[]);
    assert!(out.status.success(), "{}", stderr(&out));
    let resumed = dir.path().join("resumed");
    let out = train(&ds, &split, &resumed, &["--stop-after", "1"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let side: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(resumed.join("last.json")).unwrap()).unwrap();
    assert_eq!(side["epoch"], 1);
    let out = train(&ds, &split, &resumed, &["--resume"]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(
        tensors(&straight.join("last.safetensors")),
        tensors(&resumed.join("last.safetensors"))
    );
    let log = fs::read_to_string(resumed.join("log.csv")).unwrap();
    assert_eq!(log.lines().count(), 3, "header + 2 epochs: {log}");
    assert!(log.lines().next().unwrap().contains("val_accuracy"));

    // An existing run is not restarted without --resume or --overwrite, and --resume refuses settings
    // that would change the trajectory, naming each; the checkpoint is left as it was.
    let before = fs::read(resumed.join("last.safetensors")).unwrap();
    let out = train(&ds, &split, &resumed, &[]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("--resume"), "{}", stderr(&out));
    for (flag, value, named) in [
        ("--lr", "2e-3", "lr was 0.001, now 0.002"),
        ("--seed", "5", "seed was 0, now 5"),
        ("--batch", "3", "batch was 4, now 3"),
        ("--input-size", "32", "preset/network"),
    ] {
        let out = train(&ds, &split, &resumed, &["--resume", flag, value]);
        assert_eq!(out.status.code(), Some(1), "{flag}");
        assert!(stderr(&out).contains(named), "{flag}: {}", stderr(&out));
    }
    let out = train(&ds, &split, &resumed, &["--resume", "--no-augment"]);
    assert!(
        stderr(&out).contains("augment was true"),
        "{}",
        stderr(&out)
    );
    let out = train(&ds, &split, &resumed, &["--resume", "--cosine"]);
    assert!(
        stderr(&out).contains("cosine was false"),
        "{}",
        stderr(&out)
    );
    // GR-ConvNet's sizes mean nothing to a CFRA run: given for one, they are a usage error naming
    // them, and the run is untouched.
    let out = train(&ds, &split, &resumed, &["--resume", "--channel-size", "8"]);
    assert_eq!(out.status.code(), Some(2), "{}", stderr(&out));
    assert!(stderr(&out).contains("--channel-size"), "{}", stderr(&out));
    assert_eq!(fs::read(resumed.join("last.safetensors")).unwrap(), before);

    // A diverging loss stops with an error and writes no checkpoint.
    let diverged = dir.path().join("diverged");
    let out = train(&ds, &split, &diverged, &["--lr", "inf"]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("loss is"), "{}", stderr(&out));
    assert!(!diverged.join("last.safetensors").exists());

    // Model evaluation is deterministic and reports timing.
    let eval = || {
        let out = cfra(&[
            "eval",
            "--model",
            straight.to_str().unwrap(),
            "--dataset",
            &ds,
            "--split",
            &split,
            "--json",
        ]);
        assert!(out.status.success(), "{}", stderr(&out));
        let mut v: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
        assert!(v["timing"]["network_ms_per_image"].as_f64().unwrap() > 0.0);
        v.as_object_mut().unwrap().remove("timing");
        v
    };
    let (a, b) = (eval(), eval());
    assert_eq!(a, b);
    assert_eq!(a["images"], 3);
    assert_eq!(a["sweep"].as_array().unwrap().len(), 4);
    assert_eq!(a["model"]["arch"], "cfra");
    // Both kinds of evaluation print one report: a predictions file's has the same fields, less the
    // network's own.
    let empty = dir.path().join("no-predictions.csv");
    fs::write(&empty, "image,x,y,angle,width,height,quality\n").unwrap();
    let out = cfra(&[
        "eval",
        "--predictions",
        empty.to_str().unwrap(),
        "--dataset",
        &ds,
        "--json",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let from_csv: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    let keys = |v: &serde_json::Value| -> Vec<String> {
        let mut k: Vec<String> = v.as_object().unwrap().keys().cloned().collect();
        k.retain(|k| k != "model");
        k.sort();
        k
    };
    assert_eq!(keys(&a), keys(&from_csv));

    // Strict training needs a val set, and uses it.
    let strict = dir.path().join("strict");
    let out = train(
        &ds,
        &split,
        &strict,
        &["--protocol", "strict", "--stop-after", "1"],
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let side: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(strict.join("best.json")).unwrap()).unwrap();
    assert_eq!(side["val_set"], "val");

    // Prediction: grasps in image pixels, and maps that `cfra grasps` decodes.
    let image = Path::new(&ds).join("01/pcd0100r.png");
    let maps = dir.path().join("maps.npz");
    let out = cfra(&[
        "predict",
        "--model",
        straight.to_str().unwrap(),
        image.to_str().unwrap(),
        "--json",
        "--maps",
        maps.to_str().unwrap(),
        "--top-k",
        "3",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let predicted: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert!(predicted.as_array().unwrap().len() <= 3);
    let out = cfra(&["grasps", "--maps", maps.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    // The network takes RGB: a depth image beside it would not be read, so it is refused.
    let depth = Path::new(&ds).join("01/pcd0100d.tiff");
    let out = cfra(&[
        "predict",
        "--model",
        straight.to_str().unwrap(),
        image.to_str().unwrap(),
        "--depth",
        depth.to_str().unwrap(),
    ]);
    assert_eq!(out.status.code(), Some(1), "{}", stderr(&out));
    assert!(stderr(&out).contains("--depth"), "{}", stderr(&out));

    // A finished run extends with more epochs under a constant rate (one epoch more here) ...
    let out = train(&ds, &split, &resumed, &["--resume", "--epochs", "3"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let log = fs::read_to_string(resumed.join("log.csv")).unwrap();
    assert_eq!(log.lines().count(), 4, "header + 3 epochs: {log}");
    // ... but not with fewer epochs than it has done, and not after its annotations changed.
    let out = train(&ds, &split, &resumed, &["--resume", "--epochs", "1"]);
    assert!(
        stderr(&out).contains("has done 3 already"),
        "{}",
        stderr(&out)
    );
    let cpos = Path::new(&ds).join("01/pcd0100cpos.txt");
    let text = fs::read_to_string(&cpos).unwrap();
    let (first, rest) = text.split_once(' ').unwrap();
    let moved = first.parse::<f64>().unwrap() + 1.0;
    fs::write(&cpos, format!("{moved} {rest}")).unwrap();
    let out = train(&ds, &split, &resumed, &["--resume", "--epochs", "3"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(stderr(&out).contains("annotations was"), "{}", stderr(&out));
}

#[test]
fn tiny_network_learns_a_handful_of_samples() {
    // Eight synthetic images, trained on and evaluated on (the split's test set is its train set), no
    // augmentation: the loss must fall by more than half and the best epoch must grasp at least 80%.
    let dir = tempfile::tempdir().unwrap();
    let (ds, split) = dataset(dir.path(), 8);
    let mut s: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(&split).unwrap()).unwrap();
    let fold = &mut s["folds"][0];
    let mut all: Vec<serde_json::Value> = fold["train"].as_array().unwrap().clone();
    all.extend(fold["val"].as_array().unwrap().iter().cloned());
    all.extend(fold["test"].as_array().unwrap().iter().cloned());
    assert_eq!(all.len(), 8);
    for set in ["train", "test"] {
        fold[set] = serde_json::Value::Array(all.clone());
    }
    fold["val"] = serde_json::Value::Array(Vec::new());
    let same = dir.path().join("same.json");
    fs::write(&same, serde_json::to_string(&s).unwrap()).unwrap();
    let run = dir.path().join("overfit");
    let out = cfra(&[
        "train",
        "--dataset",
        &ds,
        "--split",
        same.to_str().unwrap(),
        "--preset",
        "tiny",
        "--batch",
        "4",
        "--lr",
        "3e-3",
        "--epochs",
        "120",
        "--no-augment",
        "-o",
        run.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let losses = epoch_losses(&run);
    assert_eq!(losses.len(), 120);
    assert!(
        losses[119] < 0.5 * losses[0],
        "loss {} -> {}",
        losses[0],
        losses[119]
    );
    let out = cfra(&[
        "eval",
        "--model",
        run.to_str().unwrap(),
        "--dataset",
        &ds,
        "--split",
        same.to_str().unwrap(),
        "--json",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: serde_json::Value = serde_json::from_str(&stdout(&out)).unwrap();
    let accuracy = v["accuracy"].as_f64().unwrap();
    eprintln!(
        "overfit: loss {:.4} -> {:.4}, accuracy {accuracy}",
        losses[0], losses[119]
    );
    assert!(
        accuracy >= 0.8,
        "accuracy on the training images {accuracy}"
    );
}

#[test]
fn gr_convnet_trains_resumes_exactly_and_evaluates_as_its_sidecar_says() {
    // GR-ConvNet (8 channels, its authors' dropout 0.1) on the synthetic set: the loss falls, a run
    // stopped after one epoch and resumed ends with the same weights (the dropout masks follow the
    // optimiser step), and `eval --model` finds the architecture in the sidecar.
    let dir = tempfile::tempdir().unwrap();
    let (ds, split) = dataset(dir.path(), 12);
    let gr = [
        "--arch",
        "grconvnet",
        "--channel-size",
        "8",
        "--epochs",
        "4",
    ];
    let straight = dir.path().join("straight");
    let out = train(&ds, &split, &straight, &gr);
    assert!(out.status.success(), "{}", stderr(&out));
    let losses = epoch_losses(&straight);
    assert!(losses[3] < losses[0], "loss {losses:?}");
    let resumed = dir.path().join("resumed");
    let out = train(
        &ds,
        &split,
        &resumed,
        &[&gr[..], &["--stop-after", "1"]].concat(),
    );
    assert!(out.status.success(), "{}", stderr(&out));
    let out = train(&ds, &split, &resumed, &[&gr[..], &["--resume"]].concat());
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(
        tensors(&straight.join("last.safetensors")),
        tensors(&resumed.join("last.safetensors"))
    );
    let side: serde_json::Value =
        serde_json::from_str(&fs::read_to_string(straight.join("best.json")).unwrap()).unwrap();
    assert_eq!(side["arch"], "grconvnet");
    assert_eq!(side["channel_size"], 8);
    // Resuming as another network is refused, naming the setting.
    let out = train(&ds, &split, &resumed, &["--resume", "--epochs", "4"]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("arch was grconvnet, now cfra"),
        "{}",
        stderr(&out)
    );
    let report = eval_json(&straight, &ds, &split);
    assert_eq!(report["model"]["arch"], "grconvnet");
    assert_eq!(report["model"]["channel_size"], 8);
    // Naming the other architecture is an error, not a silent reinterpretation.
    let out = cfra(&[
        "eval",
        "--model",
        straight.to_str().unwrap(),
        "--arch",
        "cfra",
        "--dataset",
        &ds,
        "--split",
        &split,
    ]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("--arch cfra but"), "{}", stderr(&out));
}

#[test]
fn gg_cnns_train_at_sizes_their_layers_close_on_and_evaluate_from_their_sidecars() {
    let dir = tempfile::tempdir().unwrap();
    let (ds, split) = dataset(dir.path(), 12);
    let run = dir.path().join("ggcnn");
    // 64 is not a multiple of 12: refused before anything is written, naming the setting.
    let out = train(&ds, &split, &run, &["--arch", "ggcnn"]);
    assert!(!out.status.success());
    assert!(stderr(&out).contains("--input-size"), "{}", stderr(&out));
    assert!(!run.exists());
    let args = ["--arch", "ggcnn", "--input-size", "96", "--epochs", "3"];
    let out = train(&ds, &split, &run, &args);
    assert!(out.status.success(), "{}", stderr(&out));
    let losses = epoch_losses(&run);
    assert!(losses[2] < losses[0], "loss {losses:?}");
    let report = eval_json(&run, &ds, &split);
    assert_eq!(report["model"]["arch"], "ggcnn");
    // GG-CNN2 closes on multiples of 4: the default 64 trains.
    let run2 = dir.path().join("ggcnn2");
    let out = train(&ds, &split, &run2, &["--arch", "ggcnn2", "--epochs", "1"]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(eval_json(&run2, &ds, &split)["model"]["arch"], "ggcnn2");
}

/// `cfra dataset examples` writes the batch `cfra train` steps on: the loss of the network's starting
/// weights (built from the same seed) on the written examples is the logged loss of a one-step run;
/// another epoch draws another augmentation, and bad requests are refused naming the flag.
#[test]
fn dataset_examples_are_the_batches_train_steps_on() {
    use candle_core::{Device, Tensor};
    use cfra::model::loss::loss_with;
    let dir = tempfile::tempdir().unwrap();
    let (ds, split) = dataset(dir.path(), 12);
    let (run, x0, x1) = (
        dir.path().join("run"),
        dir.path().join("x0.npz"),
        dir.path().join("x1.npz"),
    );
    let common = [
        "--arch",
        "grconvnet",
        "--input",
        "rgbd",
        "--input-size",
        "48",
        "--seed",
        "3",
    ];
    let mut args = vec![
        "--batch",
        "4",
        "--batches-per-epoch",
        "2",
        "--epochs",
        "1",
        "--channel-size",
        "8",
        "--dropout",
        "0",
    ];
    args.extend(common);
    let o = train(&ds, &split, &run, &args);
    assert!(o.status.success(), "{}", stderr(&o));
    // The first batch of epoch 0: the pass's first four samples in its order.
    let sidecar = cfra::loader::checkpoint::read_sidecar(&run.join("last.json")).unwrap();
    let dataset =
        cfra::dataset::Dataset::open(Path::new(&ds), cfra::dataset::FormatChoice::Auto).unwrap();
    let split_file = cfra::dataset::split::Split::read(Path::new(&split)).unwrap();
    let settings: cfra::train::TrainSettings =
        serde_json::from_value(sidecar.run.clone().unwrap()["settings"].clone()).unwrap();
    let set = cfra::train::examples::TrainingExamples::new(
        &dataset,
        &split_file.folds[0].train,
        &settings,
        cfra::protocol::Protocol::GrConvNet,
    )
    .unwrap();
    let order = set.order(0, 0);
    let mut ex = vec![
        "dataset", "examples", &ds, "--split", &split, "--count", "100", "-o",
    ];
    ex.push(x0.to_str().unwrap());
    ex.extend(common);
    let o = cfra(&ex);
    assert!(o.status.success(), "{}", stderr(&o));
    let arrays = cfra::npz::read_npz(&x0).unwrap();
    let (x, y) = (&arrays["x"], &arrays["target"]);
    let per = |a: &cfra::npz::Array| a.data.len() / a.shape[0];
    let pick = |a: &cfra::npz::Array| -> Vec<f32> {
        (order[..4].iter())
            .flat_map(|&i| {
                a.data[i * per(a)..(i + 1) * per(a)]
                    .iter()
                    .map(|&v| v as f32)
            })
            .collect()
    };
    let dev = Device::Cpu;
    let xt = Tensor::from_vec(pick(x), (4, 4, 48, 48), &dev).unwrap();
    let yt = Tensor::from_vec(pick(y), (4, 4, 48, 48), &dev).unwrap();
    let (net, _) = sidecar.network.build(3, &dev).unwrap();
    let recipe = net.arch_settings();
    let kernels = cfra::model::kernels::Kernels::Fast;
    let out = net.train_maps(&xt, 0).unwrap();
    let (total, _) = loss_with(&out, &yt, recipe.loss, recipe.loss_weights, kernels).unwrap();
    let ours = total.to_scalar::<f32>().unwrap() as f64;
    let logged = epoch_losses(&run)[0];
    assert!(
        (ours - logged).abs() < 1e-6 * logged,
        "{ours} against {logged}"
    );
    // Epoch 1 draws another augmentation; the output is not replaced without --overwrite.
    let mut again = ex.clone();
    let at = again.len() - common.len() - 1;
    again[at] = x1.to_str().unwrap();
    again.extend(["--epoch", "1"]);
    assert!(cfra(&again).status.success());
    assert_ne!(cfra::npz::read_npz(&x1).unwrap()["x"].data, x.data);
    let o = cfra(&ex);
    assert!(
        !o.status.success() && stderr(&o).contains("--overwrite"),
        "{}",
        stderr(&o)
    );
    for (flag, value, says) in [
        ("--part", "middle", "--part middle"),
        ("--start", "999", "--start 999"),
        ("--fold", "3", "--fold 3"),
    ] {
        let mut bad = ex.clone();
        bad.extend([flag, value, "--overwrite"]);
        let o = cfra(&bad);
        assert!(
            !o.status.success() && stderr(&o).contains(says),
            "{flag}: {}",
            stderr(&o)
        );
    }
}
