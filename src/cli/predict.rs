//! `cfra predict`: grasps for one image from a trained model, in the image's own pixels, and with a
//! camera file also in metres (`cfra::camera::metres`).

use cfra::camera::metres::{self, MetricGrasp};
use cfra::camera::{Camera, Pose};
use cfra::decode::ScoredGrasp;
use cfra::pipeline::{FramingChoice, ImageFiles};
use cfra::predictor::Predictor;
use cfra::protocol::Protocol;
use std::path::{Path, PathBuf};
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
    /// Depth image (float TIFF, or a 16-bit PNG), for depth or RGB-D models and for grasps in metres.
    #[arg(long)]
    depth: Option<PathBuf>,
    /// A camera file (cfra's JSON, a ROS calibration YAML or an echoed CameraInfo; docs/deploy.md):
    /// each grasp also in metres in the camera's frame. Needs --depth.
    #[arg(long, requires = "depth")]
    camera: Option<PathBuf>,
    /// A 4 x 4 camera-to-robot pose (four rows of four numbers): each grasp also as a gripper pose in
    /// the robot's frame.
    #[arg(long, requires = "camera")]
    camera_pose: Option<PathBuf>,
    /// The side of the window whose valid depth values' median is a grasp's depth (odd).
    #[arg(long, default_value_t = cfra::camera::metres::DEFAULT_WINDOW, value_parser = odd_window)]
    depth_window: usize,
    /// Metres a depth value stands for (default: the camera file's, else 0.001 for a PNG, 1 for a
    /// TIFF).
    #[arg(long, requires = "camera", value_parser = depth_unit)]
    depth_unit: Option<f64>,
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
    if args.depth.is_some() && args.camera.is_none() && !net.input().needs_depth() {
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
        depth: args.depth.as_deref().filter(|_| net.input().needs_depth()),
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
    if let Some(camera) = &args.camera {
        return print_in_metres(&args, camera, &grasps);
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

/// A grasp in pixels and, where its depth could be read, in metres.
#[derive(serde::Serialize)]
struct Located<'a> {
    #[serde(flatten)]
    grasp: &'a ScoredGrasp,
    /// `null` where the depth window had no valid value.
    metres: Option<MetricGrasp>,
}

/// `--camera`: each grasp with its metric form, as JSON or a table.
fn print_in_metres(
    args: &PredictArgs,
    camera_path: &Path,
    grasps: &[ScoredGrasp],
) -> anyhow::Result<ExitCode> {
    let camera = Camera::read(camera_path)?;
    let (width, height) = image::image_dimensions(&args.image)
        .map_err(|e| anyhow::anyhow!("{}: cannot read the image: {e}", args.image.display()))?;
    if (width as usize, height as usize) != (camera.width, camera.height) {
        anyhow::bail!(
            "{}: {width} x {height}, but the camera file {} is for {} x {} pictures",
            args.image.display(),
            camera_path.display(),
            camera.width,
            camera.height
        );
    }
    let pose = args.camera_pose.as_deref().map(Pose::read).transpose()?;
    let depth_path = args.depth.as_deref().expect("clap requires --depth");
    let depth = metres::read_depth(depth_path, &camera, args.depth_unit)?;
    let located: Vec<Located> = grasps
        .iter()
        .map(|g| Located {
            grasp: g,
            metres: metres::to_metres(&g.grasp, &depth, &camera, args.depth_window, pose.as_ref()),
        })
        .collect();
    for note in camera.notes() {
        eprintln!("note: {}: {note}", camera_path.display());
    }
    if args.json {
        super::print_json(&located)?;
        return Ok(ExitCode::SUCCESS);
    }
    if grasps.is_empty() {
        println!("no grasp: no peak of Q above 0.2");
    }
    super::print_grasps(grasps);
    println!();
    let frame = if pose.is_some() { "robot" } else { "camera" };
    println!(
        "{:>9} {:>9} {:>9} {:>9} {:>10} {:>8}   ({frame} frame, metres; rotation about the camera's axis)",
        "x", "y", "z", "rot_deg", "opening", "jaw"
    );
    for l in &located {
        match &l.metres {
            Some(m) => {
                let p = m.robot.as_ref().map_or(m.centre, |r| r.position);
                println!(
                    "{:>9.4} {:>9.4} {:>9.4} {:>9.2} {:>10.4} {:>8.4}",
                    p[0],
                    p[1],
                    p[2],
                    m.rotation.to_degrees(),
                    m.opening,
                    m.jaw
                );
            }
            None => println!(
                "no valid depth in the {0} x {0} window at ({1:.1}, {2:.1})",
                args.depth_window, l.grasp.grasp.x, l.grasp.grasp.y
            ),
        }
    }
    Ok(ExitCode::SUCCESS)
}

fn odd_window(s: &str) -> Result<usize, String> {
    let side = s
        .parse::<usize>()
        .map_err(|_| format!("{s:?} is not a whole number"))?;
    metres::check_window(side).map(|()| side)
}

fn depth_unit(s: &str) -> Result<f64, String> {
    let unit = s
        .parse::<f64>()
        .map_err(|_| format!("{s:?} is not a number"))?;
    metres::check_depth_unit(unit).map(|()| unit)
}
