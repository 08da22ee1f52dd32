//! `cfra predict`: grasps for one image from a trained model, in the image's own pixels.

use cfra::pipeline::{FramingChoice, ImageFiles};
use cfra::predictor::Predictor;
use cfra::protocol::Protocol;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Debug, clap::Args)]
pub struct PredictArgs {
    /// A run folder (its best checkpoint) or a checkpoint (.safetensors or .json), or (`--arch
    /// grconvnet`) GR-ConvNet weights.
    #[arg(long)]
    model: PathBuf,
    #[command(flatten)]
    network: super::network::NetworkArgs,
    /// The RGB image.
    image: PathBuf,
    /// Depth image (float TIFF), for depth or RGB-D models.
    #[arg(long)]
    depth: Option<PathBuf>,
    #[arg(long, default_value_t = 1, value_parser = super::bounded(cfra::limits::MAX_TOP_K))]
    top_k: usize,
    /// The protocol whose view and decoding are used: grconvnet (alias compat), grconvnet-0.2, ggcnn,
    /// exact, rgd or strict (`cfra protocols`; strict blurs cos and sin, the others the angle map).
    #[arg(long, default_value = "strict")]
    protocol: Protocol,
    #[arg(long)]
    json: bool,
    /// Save the raw maps in the `cfra grasps` npz format.
    #[arg(long)]
    maps: Option<PathBuf>,
    /// How the image becomes the network's input: crop (a centred 224-pixel window, as Cornell and
    /// multi-object pictures), resize (the whole image, as Jacquard's renders), or auto: resize for a
    /// square image larger than the window, crop otherwise.
    #[arg(long, default_value = "auto")]
    framing: FramingChoice,
    #[command(flatten)]
    device: super::flags::DeviceArgs,
}

pub fn run(args: PredictArgs) -> anyhow::Result<ExitCode> {
    if let Some(maps) = &args.maps {
        let mut inputs = vec![
            ("--model", args.model.as_path()),
            ("IMAGE", args.image.as_path()),
        ];
        if let Some(depth) = &args.depth {
            inputs.push(("--depth", depth.as_path()));
        }
        cfra::output::check_not_input(("--maps", maps), &inputs)?;
    }
    let device = args.device.open()?;
    let net = super::network::load(&args.model, &args.network, &device)?.net;
    if args.depth.is_some() && !net.input().needs_depth() {
        anyhow::bail!(
            "--depth: {} takes {} input, so a depth image would not be read",
            args.model.display(),
            net.input()
        );
    }
    let framing = args.framing.resolve(|| {
        image::image_dimensions(&args.image)
            .map(|(width, height)| (width as usize, height as usize))
            .map_err(|e| anyhow::anyhow!("{}: cannot read the image: {e}", args.image.display()))
    })?;
    let files = ImageFiles {
        id: &args.image.to_string_lossy(),
        origin: &args.image,
        rgb: Some(&args.image),
        depth: args.depth.as_deref(),
    };
    let (grasps, maps) =
        Predictor::new(net.as_ref(), &device).predict(files, framing, args.top_k, args.protocol)?;
    if let Some(path) = &args.maps {
        let shape = [maps.height, maps.width];
        let f32s = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
        let (q, c, s, w) = (
            f32s(&maps.q),
            f32s(&maps.cos),
            f32s(&maps.sin),
            f32s(&maps.opening),
        );
        cfra::npz::write_npz(
            path,
            &[
                ("q", &shape, &q),
                ("cos", &shape, &c),
                ("sin", &shape, &s),
                ("width", &shape, &w),
            ],
        )?;
    }
    if args.json {
        super::print_json(&grasps)?;
    } else {
        if grasps.is_empty() {
            println!("no grasp: no peak of Q above 0.2");
        }
        super::print_grasps(&grasps);
    }
    Ok(ExitCode::SUCCESS)
}
