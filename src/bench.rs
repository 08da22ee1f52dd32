//! `cfra bench`: the speed figures the issues ask for, as medians of repeated runs after a warm-up.
//!
//! Data parts (no network): decode + score of one 224x224 image (compat, top-1, one thread), a
//! 253,674-point Cornell cloud to an inpainted depth image, and reading the annotations of 1,000 Cornell
//! samples, and examples a second into the network from Jacquard-sized pictures and from an input
//! cache. Inputs are generated here, deterministically, so the figures are comparable between runs.
//! Timings are wall-clock medians; the machine's other load shows in them, so compare figures from one run.

use crate::dataset::synth::{self, Layout, SynthSettings};
use crate::dataset::{pcd, Dataset, FormatChoice};
use crate::decode::{decode_rects, DecodeSettings};
use crate::grasp::Grasp;
use crate::metric::{score_image, MetricSettings};
use crate::rng::Rng;
use crate::Result;
use serde::Serialize;
use std::time::Instant;

/// Median wall time of `f` in milliseconds over `runs` runs, after one warm-up run.
pub fn median_ms(runs: usize, mut f: impl FnMut()) -> f64 {
    f();
    let mut times: Vec<f64> = (0..runs.max(1))
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed().as_secs_f64() * 1e3
        })
        .collect();
    crate::stats::median(&mut times)
}

#[derive(Debug, Clone, Serialize)]
pub struct DataBench {
    pub threads: usize,
    /// Decode (compat, 224x224, top-1) plus score against 5 truths, one image, one thread.
    pub decode_score_ms: f64,
    /// 253,674 points from a file in the page cache to an inpainted 480x640 depth image, one thread.
    pub pcd_depth_ms: f64,
    /// The same without the inpainting.
    pub pcd_parse_ms: f64,
    /// Discover and read the annotations of 1,000 Cornell samples (rayon, all threads).
    pub annotation_scan_1000_ms: f64,
    /// Render a 4-row x 8-column grid of 224-pixel panels (rectangles, Q, angle, width), one thread.
    pub visualize_grid_ms: f64,
    /// Examples into the network a second (all threads, files in the page cache): RGB-D at 300 from
    /// generated Jacquard-layout pictures (1024 x 1024 PNG and float TIFF depth: decode, resample,
    /// normalise, targets) ...
    pub input_from_files_per_s: f64,
    /// ... and from an input cache of the same views (`pipeline::cache`).
    pub input_from_cache_per_s: f64,
}

/// Jacquard-layout pictures in the input benchmark.
const INPUT_IMAGES: usize = 24;

/// Examples a second into the network from the pictures and from a cache (see [`DataBench`]).
fn input_rates(scratch: &std::path::Path) -> Result<(f64, f64)> {
    use crate::input::Input;
    use crate::pipeline::cache::{self, Cache, CacheSettings};
    use crate::pipeline::{Source, ViewSettings};
    use rayon::prelude::*;
    let dir = scratch.join("bench_jacquard");
    if !dir.join("objects.csv").is_file() {
        let cfg = SynthSettings {
            layout: Layout::Jacquard,
            images: INPUT_IMAGES,
            seed: 4,
            point_clouds: false,
            annotations_only: false,
        };
        synth::generate(&dir, &cfg, &crate::progress::Quiet)?;
    }
    let dataset = Dataset::open(&dir, FormatChoice::Auto)?;
    let policy = ViewSettings {
        protocol: crate::protocol::Protocol::GrConvNet,
        input_size: 300,
        augment: false,
        normalisation: crate::input::Normalisation::SharedMean,
        target_width: crate::input::WIDTH_SCALE,
        window: crate::input::CORNELL_CROP,
    };
    let spec = CacheSettings::of(dataset.format.framing(), Input::Rgbd, &policy);
    let path = scratch.join("bench_jacquard.cache");
    cache::write(&dataset, &spec, &path, true, &crate::progress::Quiet)?;
    let cache = Cache::open(&path)?;
    let rate = |source: Source| {
        let ms = median_ms(3, || {
            let examples: Vec<_> = dataset
                .samples
                .par_iter()
                .map(|s| source.load(&dataset, s, Input::Rgbd, &policy, None))
                .collect::<Result<Vec<_>>>()
                .expect("bench pictures");
            std::hint::black_box(examples);
        });
        dataset.samples.len() as f64 / (ms / 1e3)
    };
    Ok((rate(Source::Files), rate(Source::Cache(&cache))))
}

/// Runs the data benchmarks; `scratch` is a folder for generated files.
pub fn data(scratch: &std::path::Path) -> Result<DataBench> {
    let (maps, truths) = synth::synthetic_maps(224, 1);
    let truth_rects: Vec<_> = truths.iter().map(Grasp::to_rect).collect();
    let params = MetricSettings::reference();
    let decode_params = DecodeSettings::reference();
    let decode_score_ms = median_ms(201, || {
        let rects = decode_rects(&maps, &decode_params, 1);
        std::hint::black_box(score_image("bench", &rects, &truth_rects, &params));
    });

    // A cloud with as many points as the dataset's pcd0100.txt, in the dataset's text format.
    let mut rng = Rng::new(2);
    let total = pcd::CORNELL_WIDTH * pcd::CORNELL_HEIGHT;
    let mut keep: Vec<usize> = (0..total).collect();
    for i in (1..keep.len()).rev() {
        keep.swap(i, rng.below(i + 1));
    }
    keep.truncate(253_674);
    keep.sort_unstable();
    let points: Vec<_> = keep
        .iter()
        .map(|&i| {
            let d = 600.0 + rng.uniform(0.0, 100.0);
            (
                [
                    d as f32 * 0.95,
                    rng.uniform(-300.0, 300.0) as f32,
                    -(rng.uniform(50.0, 150.0) as f32),
                ],
                0.0f32,
                i,
            )
        })
        .collect();
    std::fs::create_dir_all(scratch).map_err(|e| crate::Error::io(scratch, e))?;
    let cloud = scratch.join("bench_cloud.txt");
    crate::files::write_atomic(&cloud, pcd::cornell_pcd_text(&points).as_bytes())?;
    let pcd_depth_ms = median_ms(7, || {
        std::hint::black_box(pcd::depth_from_point_cloud(&cloud).expect("bench cloud"));
    });
    let pcd_parse_ms = median_ms(7, || {
        std::hint::black_box(pcd::cloud_depth(&cloud, 640, 480).expect("bench cloud"));
    });

    let ann = scratch.join("bench_annotations");
    if !ann.join("objects.csv").is_file() {
        let cfg = SynthSettings {
            layout: Layout::Cornell,
            images: 1000,
            seed: 3,
            point_clouds: false,
            annotations_only: true,
        };
        synth::generate(&ann, &cfg, &crate::progress::Quiet)?;
    }
    let annotation_scan_1000_ms = median_ms(7, || {
        std::hint::black_box(Dataset::open(&ann, FormatChoice::Auto).expect("bench annotations"));
    });
    let (input_from_files_per_s, input_from_cache_per_s) = input_rates(scratch)?;
    Ok(DataBench {
        threads: rayon::current_num_threads(),
        input_from_files_per_s,
        input_from_cache_per_s,
        decode_score_ms,
        pcd_depth_ms,
        pcd_parse_ms,
        annotation_scan_1000_ms,
        visualize_grid_ms: visualize_grid_ms(),
    })
}

/// Size of a network variant.
#[derive(Debug, Clone, Serialize)]
pub struct ModelSize {
    pub preset: String,
    pub variant: String,
    pub input_size: usize,
    pub parameters: usize,
    /// Multiply-accumulates of one forward pass (see `model::cfra::forward_macs`).
    pub forward_macs: u64,
}

/// Parameter and MAC counts of every variant of a preset (RGB input).
pub fn model_sizes(config: &crate::model::CfraSettings) -> Result<Vec<ModelSize>> {
    use crate::input::Input;
    use crate::model::{cfra, Variant};
    Variant::ALL
        .iter()
        .map(|&v| {
            let (_, varmap) = cfra::build(config, v, Input::Rgb, 0, &candle_core::Device::Cpu)?;
            Ok(ModelSize {
                preset: config.preset.clone(),
                variant: v.name().to_string(),
                input_size: config.input_size,
                parameters: cfra::parameter_count(&varmap),
                forward_macs: cfra::forward_macs(config, v, Input::Rgb),
            })
        })
        .collect()
}

/// Speed of one network variant at its preset's input size (RGB), the keys of the fast-CPU issue.
#[derive(Debug, Clone, Serialize)]
pub struct ModelSpeed {
    pub arch: String,
    pub preset: String,
    pub variant: String,
    /// GR-ConvNet's channel size.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub channel_size: Option<usize>,
    /// `cpu` or `cuda:N`.
    pub device: String,
    pub input_size: usize,
    pub threads: usize,
    /// Median ms of a batch-1 forward pass (inference mode).
    pub forward_b1_ms: f64,
    /// Median ms per image of a batch-8 forward pass (inference mode).
    pub forward_b8_ms_per_image: f64,
    /// Median seconds of a batch-8 training step: forward, loss, backward and the Adam update.
    pub train_step_b8_s: f64,
    /// With another batch asked for (`cfra bench --batch N`, 16 in the GPU check): N, and the forward
    /// pass per image and the training step at it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub batch: Option<usize>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub forward_batch_ms_per_image: Option<f64>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub train_step_batch_s: Option<f64>,
    /// The network as an ONNX file (`cfra bench --onnx DIR`), and its size in bytes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub onnx_file: Option<std::path::PathBuf>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub onnx_bytes: Option<usize>,
}

/// Times forward passes and training steps of a network (RGB input) on random input (`runs` runs after
/// a warm-up), on `dev` (each run waits for the device to finish its work: on a GPU, launches are
/// asynchronous), at batches 1 and 8 and at `batch` if given. The training step is the network's own:
/// its loss weights, its dropout. With `onnx`, the network is also written there as an ONNX file
/// (`<arch>-<variant>.onnx`).
pub fn model_speed(
    spec: &crate::model::NetworkSettings,
    runs: usize,
    dev: &candle_core::Device,
    batch: Option<usize>,
    onnx: Option<&std::path::Path>,
) -> Result<ModelSpeed> {
    use crate::model::kernels::Kernels;
    use crate::train::adam::Adam;
    use candle_core::Tensor;
    let config = &spec.config;
    let (net, varmap) = spec.build(0, dev)?;
    let exported = onnx
        .map(|dir| -> Result<(std::path::PathBuf, usize)> {
            let bytes = crate::model::export::onnx_bytes(net.as_ref(), &[])?;
            let file = dir.join(format!("{}-{}.onnx", spec.arch.name(), spec.variant.name()));
            std::fs::create_dir_all(dir).map_err(|e| crate::Error::io(dir, e))?;
            crate::files::write_atomic(&file, &bytes)?;
            Ok((file, bytes.len()))
        })
        .transpose()?;
    let recipe = net.arch_settings();
    let s = config.input_size;
    let mut rng = Rng::new(7);
    let mut random =
        |n: usize| -> Vec<f32> { (0..n).map(|_| rng.uniform(-1.0, 1.0) as f32).collect() };
    let mut batch_of = |b: usize| -> Result<(Tensor, Tensor)> {
        Ok((
            Tensor::from_vec(random(b * 3 * s * s), (b, 3, s, s), dev)?,
            Tensor::from_vec(random(b * 4 * s * s), (b, 4, s, s), dev)?,
        ))
    };
    let (x1, _) = batch_of(1)?;
    let (x8, y8) = batch_of(8)?;
    let other = batch.map(&mut batch_of).transpose()?;
    let mut failure = None;
    let mut timed = |runs: usize, f: &mut dyn FnMut() -> candle_core::Result<()>| {
        median_ms(runs, || {
            if let Err(e) = f().and_then(|()| dev.synchronize()) {
                failure.get_or_insert(e);
            }
        })
    };
    let b1 = timed(runs, &mut || net.infer_maps(&x1).map(drop));
    let b8 = timed(runs, &mut || net.infer_maps(&x8).map(drop));
    let mut adam = Adam::new(&varmap, 1e-4)?;
    let mut step = |x: &Tensor, y: &Tensor| -> candle_core::Result<()> {
        let out = net.train_maps(x, adam.step)?;
        let (total, _) = crate::model::loss::loss_with(
            &out,
            y,
            recipe.loss,
            recipe.loss_weights,
            Kernels::Fast,
        )?;
        adam.backward_step(&total)
    };
    let step8 = timed(runs, &mut || step(&x8, &y8));
    let at_batch = other.as_ref().map(|(x, y)| {
        let forward = timed(runs, &mut || net.infer_maps(x).map(drop));
        let train = timed(runs, &mut || step(x, y));
        (forward / x.dims()[0] as f64, train / 1e3)
    });
    if let Some(e) = failure {
        return Err(e.into());
    }
    Ok(ModelSpeed {
        arch: spec.arch.name().to_string(),
        preset: config.preset.clone(),
        variant: spec.variant.name().to_string(),
        channel_size: spec.channel_size,
        device: device_name(dev),
        input_size: s,
        threads: rayon::current_num_threads(),
        forward_b1_ms: b1,
        forward_b8_ms_per_image: b8 / 8.0,
        train_step_b8_s: step8 / 1e3,
        batch,
        forward_batch_ms_per_image: at_batch.map(|(f, _)| f),
        train_step_batch_s: at_batch.map(|(_, t)| t),
        onnx_bytes: exported.as_ref().map(|(_, n)| *n),
        onnx_file: exported.map(|(f, _)| f),
    })
}

/// The CPU a sitting ran on, so that figures from different machines are never mistaken for each
/// other: its model as the kernel names it, the vector extensions that decide the kernels' path, and
/// the path our kernels took (`simd::Path::detected`: AVX2 unless `CFRA_KERNEL_PATH` names another).
#[derive(Debug, Clone, Serialize)]
pub struct Machine {
    /// `model name` of /proc/cpuinfo's first processor (Linux; none elsewhere or when unreadable).
    pub cpu: Option<String>,
    /// Which of AVX2, FMA, AVX-512F, AVX-512VL and AVX-512BW the CPU has (x86-64; empty elsewhere).
    pub features: Vec<&'static str>,
    /// `avx512`, `avx2` or `portable`.
    pub kernel_path: &'static str,
    /// Every path this CPU can run, widest first (`simd::Path::available`).
    pub kernel_paths: Vec<&'static str>,
}

/// This machine's [`Machine`].
pub fn machine() -> Machine {
    use crate::model::kernels::simd::Path;
    Machine {
        cpu: cpu_model(),
        features: cpu_features(),
        kernel_path: Path::detected().name(),
        kernel_paths: Path::available().into_iter().map(Path::name).collect(),
    }
}

/// The first `model name` line of /proc/cpuinfo, read a line at a time (the file has one block a
/// processor; the first is enough).
fn cpu_model() -> Option<String> {
    use std::io::BufRead;
    let file = std::fs::File::open("/proc/cpuinfo").ok()?;
    std::io::BufReader::new(file)
        .lines()
        .map_while(|l| l.ok())
        .take(64)
        .find_map(|l| {
            let (key, value) = l.split_once(':')?;
            (key.trim() == "model name").then(|| value.trim().to_string())
        })
}

fn cpu_features() -> Vec<&'static str> {
    #[cfg(target_arch = "x86_64")]
    {
        [
            ("avx2", is_x86_feature_detected!("avx2")),
            ("fma", is_x86_feature_detected!("fma")),
            ("avx512f", is_x86_feature_detected!("avx512f")),
            ("avx512vl", is_x86_feature_detected!("avx512vl")),
            ("avx512bw", is_x86_feature_detected!("avx512bw")),
        ]
        .into_iter()
        .filter_map(|(name, has)| has.then_some(name))
        .collect()
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        Vec::new()
    }
}

/// A device as `--device` names it.
pub fn device_name(dev: &candle_core::Device) -> String {
    match dev.location() {
        candle_core::DeviceLocation::Cpu => "cpu".into(),
        candle_core::DeviceLocation::Cuda { gpu_id } => format!("cuda:{gpu_id}"),
        candle_core::DeviceLocation::Metal { gpu_id } => format!("metal:{gpu_id}"),
    }
}

/// This machine's dense single-precision GEMM rate in GFLOP/s: median of 5 products of two 1024 x 1024
/// matrices through the `gemm` crate (the library our convolutions call), all threads. The reference the
/// network's figures are put beside: what the convolutions could reach at best.
pub fn gemm_gflops() -> f64 {
    gemm_rate([1024, 1024, 1024], rayon::current_num_threads(), 5, 1)
}

/// GFLOP/s of the `gemm` crate for a row-major (m x k) times (k x n) product into a row-major m x n
/// output, the layout of the convolutions' im2col products: the median of `runs` timings of `repeat`
/// products each, on `threads` threads (1: the crate's sequential path).
pub fn gemm_rate([m, n, k]: [usize; 3], threads: usize, runs: usize, repeat: usize) -> f64 {
    let mut rng = Rng::new(3);
    let a: Vec<f32> = (0..m * k).map(|_| rng.uniform(-1.0, 1.0) as f32).collect();
    let b: Vec<f32> = (0..k * n).map(|_| rng.uniform(-1.0, 1.0) as f32).collect();
    let mut c = vec![0f32; m * n];
    let ms = median_ms(runs, || {
        for _ in 0..repeat {
            crate::model::kernels::conv::dense_matmul(&mut c, &a, &b, [m, n, k], threads);
        }
    });
    std::hint::black_box(&c);
    2.0 * (m * n * k * repeat.max(1)) as f64 / (ms * 1e6)
}

/// Median ms to render the paper-style grid of 8 images with maps (4 rows x 8 columns of 224 pixels).
pub fn visualize_grid_ms() -> f64 {
    let views: Vec<_> = (0..8)
        .map(|k| crate::visualize::synthetic_view(&format!("image-{k}"), 224, k))
        .collect();
    median_ms(5, || {
        std::hint::black_box(crate::visualize::grid(&views));
    })
}
