//! The fixtures of the newer layouts (OCID-grasp, Grasp-Anything, VMRD, GraspNet-1Billion, Jacquard V2),
//! written by hand as `tests/fixtures.rs` writes the others; it includes this file. The `.pt` files are
//! zip archives of hand-spelled records (the pickle is the opcode sequence `torch.save` writes for a
//! float32 tensor, spelled out byte by byte), the `.npy` files a hand-written header and little-endian
//! floats: neither goes through cfra's writers.

use std::io::Write;

pub const GA_SCENE_A: &str = "5d1c0a4e9b2f7c3a8e6d0b1f4a7c9e2d5b8f1a3c6e9d2b4f7a0c3e6b9d1f4a7c";
pub const GA_SCENE_B: &str = "e0f1d2c3b4a5968778695a4b3c2d1e0ff0e1d2c3b4a5968778695a4b3c2d1e0f";

/// The four rows a Grasp-Anything++ notebook prints of a real label tensor (Grasp-Anything-PG
/// `data-understanding.ipynb`): quality, x, y, opening, jaw, theta in degrees.
pub const GA_ROWS: [[f32; 6]; 4] = [
    [0.17622, 348.05, 177.32, 165.32, 37.644, 173.00],
    [0.12843, 345.24, 154.11, 118.94, 54.142, 7.609],
    [0.12802, 366.27, 179.09, 136.98, 43.567, 177.49],
    [0.10370, 348.45, 179.62, 151.67, 36.588, 10.968],
];

/// `torch.save(tensor)` of a float32 tensor of `shape` (at most two dimensions, sizes below 256): the
/// protocol-2 pickle `_rebuild_tensor_v2(persistent storage "0", 0, shape, stride, False, OrderedDict())`.
fn saved_tensor(name: &str, shape: &[u8], values: &[f32]) -> Vec<u8> {
    let numel = values.len() as u8;
    let ints = |v: &[u8]| -> Vec<u8> {
        let mut out: Vec<u8> = v.iter().flat_map(|&x| [b'K', x]).collect();
        out.push(if v.len() == 1 { 0x85 } else { 0x86 });
        out
    };
    let stride: Vec<u8> = if shape.len() == 2 {
        vec![shape[1], 1]
    } else {
        vec![1]
    };
    let mut pickle = b"\x80\x02ctorch._utils\n_rebuild_tensor_v2\nq\x00((X\x07\x00\x00\x00storageq\x01ctorch\nFloatStorage\nq\x02X\x01\x00\x00\x000q\x03X\x03\x00\x00\x00cpuq\x04K".to_vec();
    pickle.extend([numel, b't', b'q', 5, b'Q', b'K', 0]);
    pickle.extend(ints(shape));
    pickle.extend(b"q\x06");
    pickle.extend(ints(&stride));
    pickle.extend(b"q\x07\x89ccollections\nOrderedDict\nq\x08)Rq\x09tq\x0aRq\x0b.");
    let data: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
    let mut zip = zip::ZipWriter::new(std::io::Cursor::new(Vec::new()));
    let options = zip::write::SimpleFileOptions::default()
        .compression_method(zip::CompressionMethod::Stored)
        .last_modified_time(zip::DateTime::default());
    for (record, bytes) in [
        ("data.pkl", pickle.as_slice()),
        ("byteorder", b"little"),
        ("data/0", &data),
        ("version", b"3\n"),
    ] {
        zip.start_file(format!("{name}/{record}"), options).unwrap();
        zip.write_all(bytes).unwrap();
    }
    zip.finish().unwrap().into_inner()
}

/// A float32 `.npy` (version 1.0) of `rows` x 7, as `np.save` lays it out.
fn npy(rows: &[[f32; 7]]) -> Vec<u8> {
    let mut header = format!(
        "{{'descr': '<f4', 'fortran_order': False, 'shape': ({}, 7), }}",
        rows.len()
    );
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend((header.len() as u16).to_le_bytes());
    out.extend(header.bytes());
    out.extend(rows.iter().flatten().flat_map(|v| v.to_le_bytes()));
    out
}

/// OCID-grasp: a sequence with the category level (`box/`) and one without; LF endings, one space, the
/// second rectangle with half-pixel corners (rounded half to even under the reference protocols), the
/// third group three lines long (skipped, line 9).
const OCID_A: &str = "300 200\n340 200\n340 220\n300 220\n\
    250.5 300.5\n250.5 340.5\n262.5 340.5\n262.5 300.5\n\
    10 10\n20 10\n20 20\n";
const OCID_B: &str = "400 100\n440 100\n440 120\n400 120\n";
pub const OCID_A_ID: &str = "ARID20/table/top/seq08/result_2018-08-21-14-44-31";
pub const OCID_B_ID: &str = "ARID10/floor/bottom/box/seq03/result_2018-08-20-11-00-00";

/// VMRD: `x1 y1 ... x4 y4 <object index> <label>`; line 2 with a doubled space and a tab (read here),
/// line 3 with five numbers (skipped).
const VMRD_1: &str = "100.4 200.6 140.4 200.6 140.4 220.6 100.4 220.6 1 1\n\
    500  300\t540 300 540 330 500 330 2 1\n1 2 3 4 5\n";
const VMRD_2: &str = "600 400 600 440 620 440 620 400 1 1\n";

fn vmrd_xml(objects: &[(&str, u32)]) -> String {
    let mut xml =
        String::from("<annotation>\n\t<size><width>1000</width><height>750</height></size>\n");
    for (name, index) in objects {
        xml.push_str(&format!(
            "\t<object>\n\t\t<name>{name}</name>\n\t\t<index>{index}</index>\n\t\t<father></father>\n\t\t<children></children>\n\t</object>\n"
        ));
    }
    xml + "</annotation>\n"
}

/// GraspNet rows: the one graspnetAPI #11 prints, a negative centre (realsense labels after the
/// key-point fix, graspnetAPI #33) and a degenerate row (the opening point is the centre: skipped).
pub const GRASPNET_ROWS: [[f32; 7]; 3] = [
    [421.14, 501.38, 368.52, 471.48, 26.99, 0.5, 14.0],
    [-3.5, 200.0, 16.5, 200.0, 20.0, 0.9, 3.0],
    [600.0, 300.0, 600.0, 300.0, 20.0, 0.3, 1.0],
];

/// The Jacquard V2 line of lqh12345/Jacquard_V2 issue #6, and a V1-style repeat with another jaw.
const JACQUARD_V2: &str =
    "575.0;521.69834;90.0;131.095;26.3213\r\n575.0;521.69834;90.0;131.095;13.0\r\n";
pub const JACQUARD_V2_OBJECT: &str = "b16b00b5cafef00dfeedfacedeadbeef";

/// One RealSense-like camera in each form cfra reads (docs/deploy.md), and a camera-to-robot pose in
/// GR-ConvNet's `camera_pose.txt` layout.
pub const CAMERAS: [(&str, &str); 5] = [
    (
        "cameras/camera.json",
        "{\"width\": 640, \"height\": 480, \"fx\": 615.5, \"fy\": 616.25, \"cx\": 318.0, \"cy\": 241.5}\n",
    ),
    (
        "cameras/calibration.yaml",
        "image_width: 640\nimage_height: 480\ncamera_name: d435\ncamera_matrix:\n  rows: 3\n  cols: 3\n  \
         data: [615.5, 0, 318, 0, 616.25, 241.5, 0, 0, 1]\ndistortion_model: plumb_bob\n\
         distortion_coefficients:\n  rows: 1\n  cols: 5\n  data: [0, 0, 0, 0, 0]\n\
         rectification_matrix:\n  rows: 3\n  cols: 3\n  data: [1, 0, 0, 0, 1, 0, 0, 0, 1]\n",
    ),
    (
        "cameras/camera_info_ros1.yaml",
        "header:\n  seq: 3\n  stamp:\n    secs: 1700000000\n    nsecs: 5000\n  frame_id: \"camera_color_optical_frame\"\n\
         height: 480\nwidth: 640\ndistortion_model: \"plumb_bob\"\nD: [0.1, 0.0, 0.0, 0.0, 0.0]\n\
         K: [615.5, 0.0, 318.0, 0.0, 616.25, 241.5, 0.0, 0.0, 1.0]\n\
         R: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]\n\
         P: [615.5, 0.0, 318.0, 0.0, 0.0, 616.25, 241.5, 0.0, 0.0, 0.0, 1.0, 0.0]\nbinning_x: 0\nbinning_y: 0\n---\n",
    ),
    (
        "cameras/camera_info_ros2.yaml",
        "header:\n  stamp:\n    sec: 1700000000\n    nanosec: 5000\n  frame_id: camera\nheight: 480\nwidth: 640\n\
         distortion_model: plumb_bob\nd: []\nk:\n- 615.5\n- 0.0\n- 318.0\n- 0.0\n- 616.25\n- 241.5\n- 0.0\n- 0.0\n- 1.0\n\
         binning_x: 0\n---\n",
    ),
    (
        "cameras/camera_pose.txt",
        "0 -1 0 0.5\n-1 0 0 0.1\n0 0 -1 0.9\n0 0 0 1\n",
    ),
];

pub fn put_all(
    put: &mut dyn FnMut(&str, Vec<u8>),
    rgb_png: &dyn Fn(usize, usize) -> Vec<u8>,
    jpeg: &dyn Fn(usize, usize) -> Vec<u8>,
    depth_png: &dyn Fn(usize, usize) -> Vec<u8>,
) {
    for (path, text) in CAMERAS {
        put(path, text.into());
    }
    let a = "ocid/ARID20/table/top/seq08";
    put(
        &format!("{a}/Annotations/result_2018-08-21-14-44-31.txt"),
        OCID_A.into(),
    );
    put(
        &format!("{a}/rgb/result_2018-08-21-14-44-31.png"),
        rgb_png(640, 480),
    );
    put(
        &format!("{a}/depth/result_2018-08-21-14-44-31.png"),
        depth_png(640, 480),
    );
    let b = "ocid/ARID10/floor/bottom/box/seq03";
    put(
        &format!("{b}/Annotations/result_2018-08-20-11-00-00.txt"),
        OCID_B.into(),
    );
    put(
        "ocid/data_split/training_0.txt",
        "ARID10/floor/bottom/box/seq03,result_2018-08-20-11-00-00.png\n".into(),
    );
    put(
        "ocid/data_split/validation_0.txt",
        "ARID20/table/top/seq08,result_2018-08-21-14-44-31.png\n".into(),
    );
    let flat: Vec<f32> = GA_ROWS.iter().flatten().copied().collect();
    let name = format!("{GA_SCENE_A}_0");
    put(
        &format!("grasp-anything/grasp_label_positive/{name}.pt"),
        saved_tensor(&name, &[4, 6], &flat),
    );
    let name = format!("{GA_SCENE_A}_12");
    put(
        &format!("grasp-anything/grasp_label_positive/{name}.pt"),
        saved_tensor(&name, &[1, 6], &flat[..6]),
    );
    let name = format!("{GA_SCENE_B}_1");
    put(
        &format!("grasp-anything/grasp_label_positive/{name}.pt"),
        saved_tensor(&name, &[6], &flat[..6]),
    );
    put(
        &format!("grasp-anything/image/{GA_SCENE_A}.jpg"),
        jpeg(416, 416),
    );
    put("vmrd/Grasps/00001.txt", VMRD_1.into());
    put("vmrd/Grasps/00002.txt", VMRD_2.into());
    put(
        "vmrd/Annotations/00001.xml",
        vmrd_xml(&[("knife", 1), ("apple", 2)]).into(),
    );
    put(
        "vmrd/Annotations/00002.xml",
        vmrd_xml(&[("apple", 1)]).into(),
    );
    put("vmrd/JPEGImages/00001.jpg", jpeg(1000, 750));
    put("vmrd/ImageSets/Main/trainval.txt", "00001\n".into());
    put("vmrd/ImageSets/Main/test.txt", "00002\n".into());
    let s = "graspnet/scenes/scene_0100";
    put(&format!("{s}/realsense/rect/0000.npy"), npy(&GRASPNET_ROWS));
    put(&format!("{s}/realsense/rgb/0000.png"), rgb_png(1280, 720));
    put(
        &format!("{s}/realsense/depth/0000.png"),
        depth_png(1280, 720),
    );
    put(
        &format!("{s}/kinect/rect/0000.npy"),
        npy(&GRASPNET_ROWS[..1]),
    );
    put(
        "graspnet/scenes/scene_0160/realsense/rect/0003.npy",
        npy(&GRASPNET_ROWS[..1]),
    );
    let o = JACQUARD_V2_OBJECT;
    put(
        &format!("jacquard-v2/JacquardV2_Dataset_0/{o}/0_{o}_grasps.txt"),
        JACQUARD_V2.into(),
    );
}
