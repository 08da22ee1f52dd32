use ::cfra::dataset::Dataset;
use ::cfra::decode::{decode, Maps};
use ::cfra::metric::{image_best_iou, prepare_all};
use ::cfra::model::Input;
use ::cfra::pipeline::{load_example, ViewPolicy};
use ::cfra::Protocol;
fn main() {
    let root = std::env::args().nth(1).unwrap();
    let ds = Dataset::open(std::path::Path::new(&root), Default::default()).unwrap();
    for protocol in [Protocol::Compat, Protocol::Strict] {
        let policy = ViewPolicy {
            protocol,
            input_size: 112,
            augment: false,
        };
        let params = protocol.metric();
        let mut ok = 0;
        for s in &ds.samples {
            let ex = load_example(&ds, s, Input::Rgb, &policy, None).unwrap();
            let n = 112 * 112;
            let t: Vec<f64> = ex.target.iter().map(|&v| v as f64).collect();
            let maps = Maps::new(
                112,
                112,
                t[..n].to_vec(),
                t[n..2 * n].to_vec(),
                t[2 * n..3 * n].to_vec(),
                t[3 * n..].to_vec(),
            )
            .unwrap();
            let g = decode(&maps, &protocol.decode(), 1);
            let rects: Vec<_> = g.iter().map(|g| g.grasp.to_rect()).collect();
            let iou = image_best_iou(&rects, &prepare_all(&ex.truths, params.iou_mode), &params);
            if iou > params.iou_threshold {
                ok += 1;
            }
            if s.id == ds.samples[0].id {
                println!(
                    "{:?} {:?} truth0 {:?}",
                    protocol,
                    g.first().map(|g| g.grasp.clone()),
                    ex.truths[0].to_grasp()
                );
            }
        }
        println!("{protocol:?}: {ok}/{}", ds.samples.len());
    }
}
