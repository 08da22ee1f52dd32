//! The project's own fixtures (`fixtures/`): small files in every real on-disk format, each real quirk
//! included, written by [`generate`] below and committed, so that a fresh clone tests the real formats
//! without `../shared`. `fixtures/README.md` says what each file is for.
//!
//! This test checks that the committed files are byte for byte what the generator writes. After changing
//! the generator, rewrite them with `REGENERATE=1 cargo test --test fixtures`, then the expected IoUs with
//! `python3 tests/golden/make_golden.py --fixtures` (numpy + scikit-image, the reference readers and metric).
//!
//! Everything here is written by hand or drawn from flat shapes: annotation text is spelled out literally
//! (CRLF and trailing spaces included), PNGs are encoded with the `image` crate, float32 TIFFs with the
//! `tiff` crate, neither through cfra's own writers, so a change to those cannot move the fixtures.

#[path = "common/newer_fixtures.rs"]
pub mod newer;

use std::collections::BTreeMap;
use std::io::Cursor;
use std::path::{Path, PathBuf};

/// The folder of a Jacquard object (a made-up 32-hex-digit name, as the dataset's are).
pub const JACQUARD_A: &str = "a5e1b2c3d4e5f60718293a4b5c6d7e8f";
pub const JACQUARD_B: &str = "c0ffee00d15ea5e0fa11ab1e00b0a710";

/// Cornell `pcd0100cpos.txt`: three rectangles, CRLF, a trailing space after some y values (as in the
/// dataset, where it follows some lines and not others). Rectangle 1 is axis-aligned (columns 300..340,
/// rows 220..240, opening along x); rectangle 2 stands upright with half-pixel corners, which `compat`
/// rounds half to even (320.5 -> 320, 200.5 -> 200, 259.5 -> 260, 309.5 -> 310); rectangle 3 is tilted
/// (0.6 rad), written with three decimals and trailing zeros dropped, as the dataset writes them.
/// Hand-worked rectangle cases of every protocol (`tests/protocols.rs` derives each decision).
const PROTOCOL_RECTS: &str = "case,truth_x,truth_y,truth_angle_deg,truth_opening,truth_jaw,x,y,angle_deg,opening,jaw,grconvnet,grconvnet-0.2,ggcnn,exact,rgd,strict\n\
rotated-5,200,150,0,60,30,200,150,5,60,30,1,1,1,1,1,1\n\
rotated-20,200,150,0,60,30,200,150,20,60,30,1,1,1,1,0,1\n\
rotated-35,200,150,0,60,30,200,150,35,60,30,0,0,0,0,0,0\n\
wrap-4,200,150,88,60,30,200,150,-88,60,30,1,1,1,1,1,1\n\
one-row-shift,105,50.5,0,10,1,105,51.5,0,10,1,1,0,1,0,0,0\n\
far,200,150,0,60,30,300,150,0,60,30,0,0,0,0,0,0\n";

const CORNELL_0100_CPOS: &str = "300 220 \r\n340 220 \r\n340 240\r\n300 240 \r\n\
    320.5 200.5 \r\n320.5 259.5\r\n309.5 259.5 \r\n309.5 200.5\r\n\
    298.748 236.976 \r\n335.888 211.568\r\n346.052 226.424 \r\n308.912 251.832\r\n";
const CORNELL_0100_CNEG: &str = "330 200 \r\n330 260\r\n350 260 \r\n350 200\r\n";

/// Cornell `pcd0101cpos.txt`: four groups of four lines; the third has `NaN NaN` corners on its first and
/// last line (lines 9 and 12), as the dataset's `pcd0165cpos.txt` has, and is skipped; the fourth is read.
const CORNELL_0101_CPOS: &str = "250 300 \r\n290 300 \r\n290 320\r\n250 320 \r\n\
    159.003 318.382 \r\n182.59 272.039\r\n202.197 282.018 \r\n178.61 328.361\r\n\
    NaN NaN \r\n262 251 \r\n283 251 \r\nNaN NaN\r\n\
    397.361 144.17 \r\n430.709 162.388\r\n423.039 176.43 \r\n389.691 158.212\r\n";
const CORNELL_0101_CNEG: &str =
    "381.205 248.25 \r\n422.537 233.163\r\n429.395 251.95 \r\n388.063 267.037\r\n\
    240 290 \r\n240 330\r\n230 330 \r\n230 290\r\n";

/// Cornell `pcd0102cpos.txt`: one axis-aligned rectangle (columns 400..440, rows 100..120); its
/// `cneg.txt` is empty (0 bytes), as the dataset's `pcd0154cneg.txt` is.
const CORNELL_0102_CPOS: &str = "400 100 \r\n440 100 \r\n440 120\r\n400 120 \r\n";

/// The points of `pcd0101.txt`: a 5x5 block of pixels (rows 238..=242, columns 318..=322), x y z in
/// millimetres chosen so that |xyz| is a whole number of millimetres: (200, 400, 400) -> 600,
/// (280, 280, 490) -> 630, (200, 300, 600) -> 700, with signs varied.
const CLOUD_TRIPLES: [[f32; 3]; 5] = [
    [400.0, -200.0, 400.0],
    [490.0, 280.0, -280.0],
    [600.0, -200.0, -300.0],
    [400.0, 400.0, -200.0],
    [490.0, -280.0, 280.0],
];

/// Jacquard `0_<A>_grasps.txt`: `x;y;theta_deg;opening;jaw`, CRLF; the first grasp is written three times
/// with other jaw sizes and the third twice, as the dataset repeats them on consecutive lines.
const JACQUARD_A0: &str = "512.0;512.0;0.0;80.0;20.0\r\n512.0;512.0;0.0;80.0;40.0\r\n\
    512.0;512.0;0.0;80.0;10.0\r\n430.25;600.5;90.0;60.5;24.0\r\n\
    700.14815;300.89551;-45.2615;50.5;25.6211\r\n700.14815;300.89551;-45.2615;50.5;38.4316\r\n";
const JACQUARD_A1: &str = "498.65;520.25;30.0;70.0;26.0\r\n498.65;520.25;30.0;70.0;39.0\r\n\
    610.5;480.0;-60.0;44.5;22.25\r\n";
const JACQUARD_B0: &str = "300.0;700.0;12.5;90.0;30.0\r\n300.0;700.0;12.5;90.0;15.0\r\n";

/// Multi-object `rgb_0000_annotations.txt` / `rgb_0001_...`: Cornell rectangle format as the set writes it
/// (LF endings, no trailing space, decimals, some half-pixel values).
const CLUTTER_0000: &str = "400 226\n438 242\n429.3228 262.6084\n391.3228 246.6084\n\
    401.5 232.5\n436 250\n426.4893 268.7496\n391.9893 251.2496\n\
    200 100\n240 100\n240 118\n200 118\n";
const CLUTTER_0001: &str = "120.25 300.75\n160.25 300.75\n160.25 322.75\n120.25 322.75\n\
    500 380\n512.5 420.5\n496.5 425.5\n484 385\n";

/// Predictions, `image,x,y,angle,width,height,quality` (angle in radians). What each row is for, and the
/// IoUs worked out by hand, are in `fixtures/README.md` and next to the assertions in the tests.
const PREDICTIONS_CORNELL: &str = "image,x,y,angle,width,height,quality\n\
    pcd0100,330,230,0,40,20,0.9\n\
    pcd0100,320,230,0,40,20,0.4\n\
    pcd0101,270,310,0.6108652381980153,40,20,0.8\n\
    pcd0102,444,110,0,40,20,0.7\n";
const PREDICTIONS_CLUTTER: &str = "image,x,y,angle,width,height,quality\n\
    rgb_0000,220,112,0.05,40,18,0.6\n";

fn predictions_jacquard() -> String {
    format!(
        "image,x,y,angle,width,height,quality\n\
         0_{JACQUARD_A},512,512,0,80,20,0.9\n\
         1_{JACQUARD_A},498.65,520.25,-0.17453292519943295,70,26,0.8\n"
    )
}

/// An 8-bit RGB PNG of a flat table with flat rectangles on it: `(row0, row1, col0, col1, colour)`,
/// half-open ranges.
fn rgb_png(
    width: usize,
    height: usize,
    table: [u8; 3],
    boxes: &[(usize, usize, usize, usize, [u8; 3])],
) -> Vec<u8> {
    let mut data = Vec::with_capacity(width * height * 3);
    for r in 0..height {
        for c in 0..width {
            let colour = boxes
                .iter()
                .rev()
                .find(|b| (b.0..b.1).contains(&r) && (b.2..b.3).contains(&c))
                .map_or(table, |b| b.4);
            data.extend_from_slice(&colour);
        }
    }
    png(width, height, &data, image::ExtendedColorType::Rgb8)
}

fn png(width: usize, height: usize, data: &[u8], colour: image::ExtendedColorType) -> Vec<u8> {
    use image::ImageEncoder;
    let mut bytes = Vec::new();
    image::codecs::png::PngEncoder::new(&mut bytes)
        .write_image(data, width as u32, height as u32, colour)
        .unwrap();
    bytes
}

/// A float32 single-channel TIFF, LZW-compressed with `rows_per_strip` rows a strip (Jacquard's are LZW,
/// two rows a strip).
fn depth_tiff(width: usize, height: usize, data: &[f32], rows_per_strip: u32) -> Vec<u8> {
    use tiff::encoder::{colortype::Gray32Float, compression::Lzw, TiffEncoder};
    let mut buffer = Cursor::new(Vec::new());
    let mut encoder = TiffEncoder::new(&mut buffer).unwrap();
    let mut image = encoder
        .new_image_with_compression::<Gray32Float, _>(width as u32, height as u32, Lzw)
        .unwrap();
    image.rows_per_strip(rows_per_strip).unwrap();
    image.write_data(data).unwrap();
    buffer.into_inner()
}

/// A depth image: `table_m` everywhere, `value` in each half-open box `(row0, row1, col0, col1, value)`.
fn depth_map(
    width: usize,
    height: usize,
    table_m: f32,
    boxes: &[(usize, usize, usize, usize, f32)],
) -> Vec<f32> {
    let mut data = vec![table_m; width * height];
    for &(r0, r1, c0, c1, v) in boxes {
        for r in r0..r1 {
            data[r * width + c0..r * width + c1].fill(v);
        }
    }
    data
}

/// `pcd0101.txt`: the Cornell PCD v0.7 ASCII header as the dataset writes it (no VERSION line, a
/// VIEWPOINT line), then `x y z rgb index` lines, index = row * 640 + column.
fn cornell_point_cloud() -> String {
    let mut lines = Vec::new();
    for (k, r) in (238..=242).enumerate() {
        for (j, c) in (318..=322).enumerate() {
            let [x, y, z] = CLOUD_TRIPLES[(k + j) % CLOUD_TRIPLES.len()];
            // rgb is a packed float in the dataset, 0 on its first line: both kinds appear here.
            let rgb = if (k + j) % 2 == 0 {
                "0".to_string()
            } else {
                "4.808e+06".to_string()
            };
            lines.push(format!("{x:.3} {y:.3} {z:.4} {rgb} {}", r * 640 + c));
        }
    }
    format!(
        "# .PCD v.7 - Point Cloud Data file format\nFIELDS x y z rgb index\nSIZE 4 4 4 4 4\n\
         TYPE F F F F U\nCOUNT 1 1 1 1 1\nWIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\n\
         DATA ascii\n{}\n",
        lines.join("\n"),
        n = lines.len()
    )
}

/// Every fixture file, by path relative to `fixtures/`.
pub fn generate() -> BTreeMap<String, Vec<u8>> {
    let mut files: BTreeMap<String, Vec<u8>> = BTreeMap::new();
    let mut put = |path: &str, bytes: Vec<u8>| {
        files.insert(path.to_string(), bytes);
    };
    // Cornell: 640x480 images, the dataset's size.
    let (w, h) = (640, 480);
    put("protocols/rects.csv", PROTOCOL_RECTS.into());
    put("cornell/01/pcd0100cpos.txt", CORNELL_0100_CPOS.into());
    put("cornell/01/pcd0100cneg.txt", CORNELL_0100_CNEG.into());
    put(
        "cornell/01/pcd0100r.png",
        rgb_png(w, h, [156, 128, 96], &[(205, 255, 290, 350, [40, 90, 200])]),
    );
    put(
        "cornell/01/pcd0100d.tiff",
        depth_tiff(
            w,
            h,
            &depth_map(w, h, 0.7, &[(205, 255, 290, 350, 0.65)]),
            h as u32,
        ),
    );
    put("cornell/01/pcd0101cpos.txt", CORNELL_0101_CPOS.into());
    put("cornell/01/pcd0101cneg.txt", CORNELL_0101_CNEG.into());
    put(
        "cornell/01/pcd0101r.png",
        rgb_png(
            w,
            h,
            [120, 124, 118],
            &[(295, 325, 245, 295, [200, 60, 40])],
        ),
    );
    put("cornell/01/pcd0101.txt", cornell_point_cloud().into());
    put("cornell/01/pcd0102cpos.txt", CORNELL_0102_CPOS.into());
    put("cornell/01/pcd0102cneg.txt", Vec::new());
    // Jacquard: 1024x1024, object A's view 0 complete, its view 1 and object B annotations only.
    let s = 1024;
    let a0 = format!("jacquard/{JACQUARD_A}/0_{JACQUARD_A}");
    put(&format!("{a0}_grasps.txt"), JACQUARD_A0.into());
    let object = (472, 552, 452, 572);
    put(
        &format!("{a0}_RGB.png"),
        rgb_png(
            s,
            s,
            [210, 210, 205],
            &[(object.0, object.1, object.2, object.3, [30, 160, 70])],
        ),
    );
    let mut mask = vec![0u8; s * s];
    for r in object.0..object.1 {
        mask[r * s + object.2..r * s + object.3].fill(255);
    }
    put(
        &format!("{a0}_mask.png"),
        png(s, s, &mask, image::ExtendedColorType::L8),
    );
    let perfect = depth_map(s, s, 1.5, &[(object.0, object.1, object.2, object.3, 1.45)]);
    put(
        &format!("{a0}_perfect_depth.tiff"),
        depth_tiff(s, s, &perfect, 2),
    );
    // Stereo: the object 2 mm nearer than it is, and -1.0 (no value) in its shadow and a small patch.
    let stereo = depth_map(
        s,
        s,
        1.5,
        &[
            (object.0, object.1, object.2, object.3, 1.448),
            (object.1, object.1 + 12, object.2 + 8, object.3 + 8, -1.0),
            (100, 104, 900, 910, -1.0),
        ],
    );
    put(
        &format!("{a0}_stereo_depth.tiff"),
        depth_tiff(s, s, &stereo, 2),
    );
    put(
        &format!("jacquard/{JACQUARD_A}/1_{JACQUARD_A}_grasps.txt"),
        JACQUARD_A1.into(),
    );
    put(
        &format!("jacquard/{JACQUARD_B}/0_{JACQUARD_B}_grasps.txt"),
        JACQUARD_B0.into(),
    );
    // Multi-object: annotations, and one 640x480 image in `images/` (the set's own images were never
    // published; this is one of the places the reader looks).
    put(
        "clutter/annotations/rgb_0000_annotations.txt",
        CLUTTER_0000.into(),
    );
    put(
        "clutter/annotations/rgb_0001_annotations.txt",
        CLUTTER_0001.into(),
    );
    put(
        "clutter/images/rgb_0000.png",
        rgb_png(
            w,
            h,
            [90, 90, 96],
            &[
                (225, 270, 390, 440, [220, 200, 40]),
                (98, 120, 198, 242, [60, 60, 220]),
            ],
        ),
    );
    let table = |w, h| {
        rgb_png(
            w,
            h,
            [150, 140, 120],
            &[(
                h / 2 - 20,
                h / 2 + 20,
                w / 2 - 40,
                w / 2 + 40,
                [200, 40, 40],
            )],
        )
    };
    let jpeg = |w: usize, h: usize| {
        let mut bytes = Vec::new();
        let data: Vec<u8> = (0..w * h)
            .flat_map(|i| {
                if (i / w / 250 + i % w / 250).is_multiple_of(2) {
                    [150, 140, 120]
                } else {
                    [40, 90, 200]
                }
            })
            .collect();
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut bytes, 75)
            .encode(&data, w as u32, h as u32, image::ExtendedColorType::Rgb8)
            .unwrap();
        bytes
    };
    let depth_mm = |w: usize, h: usize| {
        let data: Vec<u8> = (0..w * h)
            .flat_map(|i| if i / w == h / 2 { 650u16 } else { 700 }.to_ne_bytes())
            .collect();
        png(w, h, &data, image::ExtendedColorType::L16)
    };
    newer::put_all(&mut put, &table, &jpeg, &depth_mm);
    put("predictions/cornell.csv", PREDICTIONS_CORNELL.into());
    put("predictions/jacquard.csv", predictions_jacquard().into());
    put("predictions/clutter.csv", PREDICTIONS_CLUTTER.into());
    files
}

fn fixtures_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures")
}

/// The files under `fixtures/` other than its README, by relative path.
fn committed() -> BTreeMap<String, Vec<u8>> {
    let root = fixtures_dir();
    walkdir::WalkDir::new(&root)
        .into_iter()
        .map(Result::unwrap)
        .filter(|e| e.file_type().is_file() && e.file_name() != "README.md")
        .map(|e| {
            let rel = e.path().strip_prefix(&root).unwrap();
            (
                rel.to_string_lossy().replace('\\', "/"),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect()
}

#[test]
fn committed_fixtures_are_what_the_generator_writes() {
    let generated = generate();
    if std::env::var_os("REGENERATE").is_some() {
        for (rel, bytes) in &generated {
            let path = fixtures_dir().join(rel);
            std::fs::create_dir_all(path.parent().unwrap()).unwrap();
            std::fs::write(&path, bytes).unwrap();
        }
        for rel in committed().keys().filter(|k| !generated.contains_key(*k)) {
            std::fs::remove_file(fixtures_dir().join(rel)).unwrap();
        }
    }
    let on_disk = committed();
    let names = |m: &BTreeMap<String, Vec<u8>>| m.keys().cloned().collect::<Vec<_>>();
    assert_eq!(
        names(&on_disk),
        names(&generated),
        "fixtures/ holds other files than the generator writes (REGENERATE=1 rewrites them)"
    );
    for (rel, bytes) in &generated {
        assert!(
            on_disk[rel] == *bytes,
            "fixtures/{rel} differs from what the generator writes (REGENERATE=1 rewrites it)"
        );
    }
    let total: usize = on_disk.values().map(Vec::len).sum();
    assert!(total < 512 * 1024, "fixtures/ grew to {total} bytes");
}
