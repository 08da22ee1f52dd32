//! What each protocol chooses, stated for people and scripts (`cfra protocols [--json]`), with the source
//! of each choice. The numbers are read from the settings the code runs ([`Protocol::metric`],
//! [`Protocol::decode`]), so this list cannot drift from what scoring does.

use super::{Protocol, ALL};
use crate::metric::IouMode;
use serde::Serialize;

/// Where a choice comes from: a repository, a file in it and a commit.
#[derive(Debug, Clone, Serialize)]
pub struct Source {
    pub choice: &'static str,
    pub repository: &'static str,
    pub file: &'static str,
    pub commit: &'static str,
}

/// One protocol's choices.
#[derive(Debug, Clone, Serialize)]
pub struct Choices {
    pub name: &'static str,
    pub aliases: Vec<&'static str>,
    /// The pipeline it stands for.
    pub pipeline: &'static str,
    pub peak_min_distance: usize,
    pub peak_threshold_abs: f64,
    pub q_sigma: f64,
    pub angle_sigma: f64,
    pub width_sigma: f64,
    /// `angle-then-blur` (the reference) or `blur-then-angle`.
    pub angle_order: &'static str,
    /// Decoded opening = width map x this.
    pub width_scale: f64,
    pub width_target: &'static str,
    pub crop: &'static str,
    pub window: &'static str,
    pub truth_corners: &'static str,
    pub jacquard_frame: &'static str,
    pub iou: IouMode,
    pub iou_threshold: f64,
    pub angle_threshold_deg: f64,
    pub angle_test: &'static str,
    pub top_k: usize,
    pub truths_counted: &'static str,
    pub epoch_selection: &'static str,
    pub sources: Vec<Source>,
}

const GRCONVNET: &str = "skumra/robotic-grasping";
const GGCNN: &str = "dougsm/ggcnn";
const SKIMAGE: &str = "scikit-image/scikit-image";

fn source(
    choice: &'static str,
    repository: &'static str,
    file: &'static str,
    commit: &'static str,
) -> Source {
    Source {
        choice,
        repository,
        file,
        commit,
    }
}

/// The sources of the choices GR-ConvNet v0.3.0 and later make (the protocol files are the same from
/// bdd4936 to 183c6f6; 9eec736 restored the peak settings).
fn grconvnet_sources() -> Vec<Source> {
    vec![
        source(
            "peaks 20 / 0.2, top-k, angle test with the wrap, IoU > 0.25, raster IoU",
            GRCONVNET,
            "utils/dataset_processing/grasp.py",
            "9eec736",
        ),
        source(
            "blur of Q, angle and width maps; width x 150",
            GRCONVNET,
            "inference/post_process.py",
            "bdd4936",
        ),
        source(
            "Cornell corners int(round(float)); label-centred crop; test-time rotate(0) / zoom(1) truncation",
            GRCONVNET,
            "utils/data/cornell_data.py, utils/dataset_processing/grasp.py",
            "183c6f6",
        ),
        source(
            "width target clip(w, 0, out / 2) / (out / 2)",
            GRCONVNET,
            "utils/data/grasp_data.py",
            "ba13afd",
        ),
        source(
            "best epoch on the test split",
            GRCONVNET,
            "train_network.py",
            "183c6f6",
        ),
        source(
            "polygon fill: pixel centres inside, on an edge or on a vertex (0.18 and later)",
            SKIMAGE,
            "skimage/_shared/geometry.pyx (PR #5029)",
            "PR #5029",
        ),
    ]
}

impl Protocol {
    /// This protocol's choices.
    #[allow(clippy::too_many_lines)] // a table of values: each protocol's stated choices and sources
    pub fn choices(self) -> Choices {
        let m = self.metric();
        let d = self.decode();
        let mut sources = grconvnet_sources();
        let pipeline = match self {
            Protocol::GrConvNet => {
                "GR-ConvNet v0.3.0 and later (robotic-grasping bdd4936 .. 183c6f6)"
            }
            Protocol::GrConvNet02 => {
                sources[0] = source(
                    "peaks 10 / 0.02 (v0.1.0 .. v0.2.2); the published Cornell weights came in fd305b0",
                    GRCONVNET,
                    "utils/dataset_processing/grasp.py",
                    "19734c5 .. 08efed7",
                );
                sources[5] = source(
                    "polygon fill before 0.18: the half-open crossing test (pnpoly)",
                    SKIMAGE,
                    "skimage/_shared/geometry.pxd (before PR #5029)",
                    "before PR #5029",
                );
                "GR-ConvNet v0.1.0 .. v0.2.2 (robotic-grasping 19734c5 .. 08efed7), scikit-image before 0.18"
            }
            Protocol::GgCnn => {
                sources.truncate(1);
                sources.push(source(
                    "angle test with the wrap (PR #15); decoding and peaks as GR-ConvNet v0.3.0",
                    GGCNN,
                    "utils/dataset_processing/grasp.py, evaluation.py",
                    "69e2823",
                ));
                sources.push(source(
                    "width target clip(w, 0, 150) / 150; 300 window; best epoch on 249 augmented test samples",
                    GGCNN,
                    "utils/data/grasp_data.py, train_ggcnn.py",
                    "f10fc95",
                ));
                "GG-CNN (dougsm/ggcnn master)"
            }
            Protocol::Exact => {
                sources = vec![source(
                    "shapely polygons, IoU > 0.25, |d| < 30 or ||d| - 180| < 30 degrees, any truth",
                    "stefan-ainetter/grasp_det_seg_cnn",
                    "scripts/evaluate_det_seg_OCID.py (calc_jacc_IOU)",
                    "2492d5e",
                )];
                "exact-polygon evaluators (grasp_det_seg_cnn's OCID evaluation); decoding and crop as grconvnet"
            }
            Protocol::Rgd => {
                sources = vec![source(
                    "shapely polygons, IoU > 0.25, first edges' angle folded to <= 90 and < 10 degrees, one best proposal",
                    "ivalab/grasp_multiObject_multiGrasp",
                    "tools/eval_graspRGD.py~",
                    "51ebccf",
                )];
                "ivalab's RGD evaluator; decoding and crop as grconvnet"
            }
            Protocol::Strict => {
                sources = Vec::new();
                "cfra's corrected protocol (docs/protocol.md)"
            }
        };
        Choices {
            name: self.name(),
            aliases: if self == Protocol::GrConvNet {
                vec!["compat"]
            } else {
                Vec::new()
            },
            pipeline,
            peak_min_distance: d.min_distance,
            peak_threshold_abs: d.threshold,
            q_sigma: d.q_sigma,
            angle_sigma: d.angle_sigma,
            width_sigma: d.width_sigma,
            angle_order: if d.blur_vectors {
                "blur-then-angle"
            } else {
                "angle-then-blur"
            },
            width_scale: d.width_scale,
            width_target: if self.authors_width_target() {
                "the network's authors' (GR-ConvNet: opening / (output / 2); GG-CNN, CFRA: opening / 150)"
            } else {
                "opening / 150 for every network"
            },
            crop: if self.label_centred_crop() {
                "centred on the truncated mean of the (rounded) truth corners, clamped to the image"
            } else {
                "the image's centre (no label used)"
            },
            window: "the network's (CFRA and GR-ConvNet 224, GG-CNN 300)",
            truth_corners: if self.rounds_cornell_corners() {
                "Cornell-format corners rounded half to even"
            } else {
                "as annotated (floats)"
            },
            jacquard_frame: if self.scores_in_network_frame() {
                "the network's: x input / 1024, truths truncated to integers"
            } else {
                "the file's 1024 pixels"
            },
            iou: m.iou_mode,
            iou_threshold: m.iou_threshold,
            angle_threshold_deg: m.angle_threshold_deg(),
            angle_test: if m.angle_inclusive {
                "difference modulo 180 degrees at most the threshold"
            } else {
                "difference modulo 180 degrees strictly below the threshold"
            },
            top_k: m.top_k,
            truths_counted: "every positive rectangle of the image",
            epoch_selection: if self.selects_on_validation() {
                "best epoch on the split's validation set"
            } else {
                "best epoch on the test set (as the reference scripts)"
            },
            sources,
        }
    }
}

/// Every protocol's choices, in table order.
pub fn all() -> Vec<Choices> {
    ALL.iter().map(|p| p.choices()).collect()
}
