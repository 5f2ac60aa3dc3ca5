//! `picture`: sizes of every figure, exact colours where they are known (surface views, material
//! slices, the colour map), and bad input.

mod common;

use common::{assert_fails_cleanly, run_ok, s};
use printvol::io::npy::write_array;
use printvol::io::png::{Rgb8, read_png, write_png};
use printvol::materials::{AIR, BLACK, CYAN, MAGENTA, TRANSPARENT, WHITE, YELLOW};
use printvol::metrics::color::delta_e2000_linear_rgb;
use printvol::picture::charts::{PANEL_GAP, PANEL_HEIGHT, PANEL_LABEL_ROOM, PANEL_WIDTH, colour_bar_canvas};
use printvol::picture::colormap::viridis;
use printvol::picture::figures::{self, CompareOptions, Labelled, de_colour};
use printvol::picture::font::text_width;
use printvol::volume::{PRINTER_VOXEL_MM_XYZ, Volume};
use std::path::Path;

const EXE: &str = env!("CARGO_BIN_EXE_picture");
const GREY: [u8; 3] = [128, 128, 128];

/// Runs `picture` and reads back the PNG it wrote.
fn picture(args: &[&str], output: &Path) -> Rgb8 {
    let mut all = args.to_vec();
    all.extend(["-o", s(output)]);
    run_ok(EXE, &all);
    read_png(output).unwrap()
}

// ---------------------------------------------------------------------------------------------
// surface
// ---------------------------------------------------------------------------------------------

/// A 3 × 2 × 2 (z, y, x) volume of cubic 0.1 mm voxels and three surface voxels:
/// (2, 0, 0) linear (0.5, 0.25, 1.0), (1, 0, 0) below it linear (0.1, 0.8, 0.02), and (0, 1, 1)
/// linear (1.7, 0.0, −0.2) (clamped).
fn surface_case(dir: &Path) -> (String, String, String) {
    let volume = Volume::filled([3, 2, 2], WHITE, [0.1; 3]);
    let v = dir.join("vol.npy");
    volume.save(&v, None).unwrap();
    let positions = dir.join("positions.npy");
    write_array(&positions, &[3, 3], &[2i32, 0, 0, 1, 0, 0, 0, 1, 1]).unwrap();
    let values = dir.join("appearance.npy");
    write_array(&values, &[3, 3], &[0.5f32, 0.25, 1.0, 0.1, 0.8, 0.02, 1.7, 0.0, -0.2]).unwrap();
    (s(&values).into(), s(&positions).into(), s(&v).into())
}

// sRGB bytes of those linear values, computed with Python's float formula, rounded to nearest.
const FIRST: [u8; 3] = [188, 137, 255];
const SECOND: [u8; 3] = [89, 231, 39];
const THIRD: [u8; 3] = [255, 0, 0];

#[test]
fn surface_shows_the_nearest_voxel_in_srgb() {
    let dir = tempfile::tempdir().unwrap();
    let (values, positions, volume) = surface_case(dir.path());
    let out = dir.path().join("top.png");
    let args = |axis: &'static str| -> Vec<String> {
        ["surface", "--values", &values, "--positions", &positions, "--shape-like", &volume, "--axis", axis]
            .map(String::from)
            .to_vec()
    };
    let run = |axis: &'static str| {
        let a = args(axis);
        picture(&a.iter().map(String::as_str).collect::<Vec<_>>(), &out)
    };
    // From +z (x right, y up): (y 0, x 0) is the bottom-left pixel and shows the top voxel.
    let top = run("+z");
    assert_eq!((top.width, top.height), (2, 2));
    assert_eq!(top.get(0, 1), FIRST);
    assert_eq!(top.get(1, 0), THIRD);
    assert_eq!((top.get(0, 0), top.get(1, 1)), (GREY, GREY), "pixels with no voxel are grey");
    // From −z the nearest voxel of the (0, 0) column is z = 1, and x runs right to left.
    let bottom = run("-z");
    assert_eq!(bottom.get(1, 1), SECOND);
    assert_eq!(bottom.get(0, 0), THIRD);
    // From +x (y right, z up): z = 2 is the top row.
    let side = run("+x");
    assert_eq!((side.width, side.height), (2, 3));
    assert_eq!(side.get(0, 0), FIRST);
    assert_eq!(side.get(0, 1), SECOND);
    assert_eq!(side.get(1, 2), THIRD);
    assert_eq!(side.get(1, 0), GREY);
}

#[test]
fn surface_pixels_are_square_in_millimetres() {
    let dir = tempfile::tempdir().unwrap();
    let (shape, v) = ([10, 6, 8], dir.path().join("printer.npy"));
    Volume::filled(shape, WHITE, PRINTER_VOXEL_MM_XYZ).save(&v, None).unwrap();
    let positions = dir.path().join("p.npy");
    write_array(&positions, &[1, 3], &[9i32, 5, 7]).unwrap();
    let values = dir.path().join("a.npy");
    write_array(&values, &[1, 3], &[1.0f32; 3]).unwrap();
    let out = dir.path().join("out.png");
    let [hx, hy, hz] = PRINTER_VOXEL_MM_XYZ;
    let base = ["surface", "--values", s(&values), "--positions", s(&positions), "--shape-like", s(&v)];
    // From +z: pixels of hx = 0.0423 mm, so y (0.0847 mm voxels) doubles.
    let top = picture(&[&base[..], &["--axis", "+z"]].concat(), &out);
    assert_eq!((top.width, top.height), (8, (6.0 * hy / hx).round() as usize));
    // The voxel (z 9, y 5, x 7) is the top-right corner, two pixels high.
    assert_eq!((top.get(7, 0), top.get(7, 1), top.get(7, 2)), ([255; 3], [255; 3], GREY));
    // From −y: x right, z up; pixels of hz = 0.027 mm.
    let front = picture(&[&base[..], &["--axis", "-y"]].concat(), &out);
    assert_eq!((front.width, front.height), ((8.0 * hx / hz).round() as usize, 10));
    // An explicit pixel size.
    let coarse = picture(&[&base[..], &["--axis", "+x", "--pixel-mm", "0.1"]].concat(), &out);
    assert_eq!((coarse.width, coarse.height), ((6.0 * hy / 0.1).round() as usize, (10.0 * hz / 0.1).round() as usize));
}

// ---------------------------------------------------------------------------------------------
// slice
// ---------------------------------------------------------------------------------------------

#[test]
fn volume_slices_show_materials_in_their_colours() {
    let dir = tempfile::tempdir().unwrap();
    // (z, y, x) = (2, 2, 7): z = 1 holds the seven labels along x at y = 0 and air at y = 1.
    let mut labels = vec![AIR; 28];
    let materials = [CYAN, MAGENTA, YELLOW, BLACK, WHITE, AIR, TRANSPARENT];
    for (x, &m) in materials.iter().enumerate() {
        labels[14 + x] = m;
        labels[x] = BLACK;
    }
    let v = dir.path().join("v.npy");
    Volume::new([2, 2, 7], labels, [0.1; 3]).save(&v, None).unwrap();
    let out = dir.path().join("slice.png");
    let img = picture(&["slice", "--volume", s(&v), "--axis", "z", "--index", "1"], &out);
    assert_eq!((img.width, img.height), (7, 2));
    let colours = [[0, 255, 255], [255, 0, 255], [255, 255, 0], [0, 0, 0], [255, 255, 255], GREY, [173, 216, 230]];
    for (x, c) in colours.iter().enumerate() {
        // y = 0 is the bottom row in a top-down view.
        assert_eq!(img.get(x, 1), *c, "material {} at x = {x}", materials[x]);
        assert_eq!(img.get(x, 0), GREY);
    }
    // A vertical cut at y = 0: x right, z up, so z = 1 is the top row.
    let cut = picture(&["slice", "--volume", s(&v), "--axis", "y", "--index", "0"], &out);
    assert_eq!((cut.width, cut.height), (7, 2));
    assert_eq!((cut.get(0, 0), cut.get(0, 1)), ([0, 255, 255], [0, 0, 0]));
}

#[test]
fn pyramid_slices_use_the_colour_map_with_a_scale_bar() {
    let dir = tempfile::tempdir().unwrap();
    let shape = [3usize, 9, 2, 3, 4, 2];
    let len: usize = shape.iter().product();
    // Channel 1, level 2, σa: value = x + 4·y (0 … 11) on z = 1; everything else 0.
    let mut data = vec![0f32; len];
    for y in 0..3 {
        for x in 0..4 {
            let voxel = (3 + y) * 4 + x;
            data[((9 + 2) * 24 + voxel) * 2 + 1] = (x + 4 * y) as f32;
        }
    }
    let p = dir.path().join("pyramid.npy");
    write_array(&p, &shape, &data).unwrap();
    let out = dir.path().join("field.png");
    let args = [
        "slice",
        "--pyramid",
        s(&p),
        "--channel",
        "1",
        "--level",
        "2",
        "--coefficient",
        "sigma_a",
        "--axis",
        "z",
        "--index",
        "1",
    ];
    let img = picture(&args, &out);
    let title = "σa G, level 2, z = 1";
    assert_eq!((img.width, img.height), colour_bar_canvas(4, 3, title));
    // The field is drawn at (10, 24): its top-right pixel is y = 2, x = 3 (the maximum, 11).
    assert_eq!(img.get(10 + 3, 24), viridis(1.0));
    assert_eq!(img.get(10, 24 + 2), viridis(0.0));
    assert_eq!(img.get(10 + 1, 24 + 1), viridis(5.0 / 11.0));
    // A fixed top of the scale.
    let mut fixed = args.to_vec();
    fixed.extend(["--max", "22"]);
    let img = picture(&fixed, &out);
    assert_eq!(img.get(10 + 3, 24), viridis(0.5));
}

// ---------------------------------------------------------------------------------------------
// scatter, curves, panel
// ---------------------------------------------------------------------------------------------

fn count(img: &Rgb8, rgb: [u8; 3]) -> usize {
    img.data.chunks_exact(3).filter(|p| *p == rgb).count()
}

#[test]
fn scatter_has_one_panel_per_level() {
    let dir = tempfile::tempdir().unwrap();
    let shape = [3usize, 9, 2, 2, 2, 2];
    let len: usize = shape.iter().product();
    let target: Vec<f32> = (0..len).map(|i| [0.0, 2.0, 9.0][i % 3]).collect();
    let prediction: Vec<f32> = target.iter().enumerate().map(|(i, v)| v + 0.3 * ((i * 7 % 5) as f32 - 2.0)).collect();
    let (t, p) = (dir.path().join("t.npy"), dir.path().join("p.npy"));
    write_array(&t, &shape, &target).unwrap();
    write_array(&p, &shape, &prediction).unwrap();
    let out = dir.path().join("scatter.png");
    let all = picture(&["scatter", "--target", s(&t), "--prediction", s(&p)], &out);
    assert_eq!((all.width, all.height), (3 * PANEL_WIDTH, 3 * PANEL_HEIGHT));
    let one = picture(&["scatter", "--target", s(&t), "--prediction", s(&p), "--level", "4", "--channel", "2"], &out);
    assert_eq!((one.width, one.height), (PANEL_WIDTH, PANEL_HEIGHT));
    let red = printvol::picture::colormap::RED;
    assert!(count(&one, red) > 20, "prediction points are drawn in red");

    // Stencils work the same way.
    let st = [2usize, 3, 9, 9, 3, 6, 2];
    let n: usize = st.iter().product();
    let values: Vec<f32> = (0..n).map(|i| (i % 11) as f32).collect();
    let sp = dir.path().join("s.npy");
    write_array(&sp, &st, &values).unwrap();
    let img = picture(&["scatter", "--target", s(&sp), "--prediction", s(&sp), "--level", "0"], &out);
    assert_eq!((img.width, img.height), (PANEL_WIDTH, PANEL_HEIGHT));
}

#[test]
fn curves_plot_one_panel_per_field() {
    let dir = tempfile::tempdir().unwrap();
    let log = dir.path().join("training.jsonl");
    let mut text = String::from("{\"event\": \"start\", \"tool\": \"train-repnet\"}\n\n");
    for e in 1..=30 {
        let loss = 0.1 / e as f64;
        text += &format!(
            "{{\"event\": \"epoch\", \"epoch\": {e}, \"loss\": {loss}, \"psnr\": {}}}\n",
            20.0 + e as f64 * 0.4
        );
    }
    std::fs::write(&log, text).unwrap();
    let out = dir.path().join("curves.png");
    let img = picture(&["curves", "--log", s(&log), "--x", "epoch", "--y", "loss,psnr", "--log-y", "loss"], &out);
    assert_eq!((img.width, img.height), (2 * PANEL_WIDTH, PANEL_HEIGHT));
    assert!(count(&img, printvol::picture::colormap::LINE) > 100, "the curves are drawn");
    let one = picture(&["curves", "--log", s(&log), "--y", "psnr"], &out);
    assert_eq!((one.width, one.height), (PANEL_WIDTH, PANEL_HEIGHT));
}

#[test]
fn panels_sit_side_by_side_under_their_labels() {
    let dir = tempfile::tempdir().unwrap();
    let (a, b) = (dir.path().join("a.png"), dir.path().join("b.png"));
    write_png(&a, &Rgb8::new(40, 30, [255, 0, 0])).unwrap();
    write_png(&b, &Rgb8::new(20, 50, [0, 0, 255])).unwrap();
    let out = dir.path().join("panel.png");
    let img = picture(&["panel", "--label", "Config A", "--image", s(&a), "--label", "D", "--image", s(&b)], &out);
    let first = 40.max(text_width("Config A", 2));
    let second = 20.max(text_width("D", 2));
    assert_eq!(img.width, PANEL_GAP + first + PANEL_GAP + second + PANEL_GAP);
    assert_eq!(img.height, PANEL_GAP + PANEL_LABEL_ROOM + 50 + PANEL_GAP);
    let top = PANEL_GAP + PANEL_LABEL_ROOM;
    assert_eq!(img.get(PANEL_GAP + (first - 40) / 2, top), [255, 0, 0]);
    assert_eq!(img.get(2 * PANEL_GAP + first + (second - 20) / 2, top + 49), [0, 0, 255]);
}

// ---------------------------------------------------------------------------------------------
// compare, sides
// ---------------------------------------------------------------------------------------------

/// surface_case's volume and positions with a reference (its appearance) and a config that is
/// off by a known ΔE2000 at (2, 0, 0), equal at (1, 0, 0) and far off (clamped) at (0, 1, 1).
struct CompareCase {
    values: String,
    positions: String,
    volume: String,
    config: String,
    reference_rgb: Vec<f32>,
    config_rgb: Vec<f32>,
}

fn compare_case(dir: &Path) -> CompareCase {
    let (values, positions, volume) = surface_case(dir);
    let reference_rgb = vec![0.5f32, 0.25, 1.0, 0.1, 0.8, 0.02, 1.7, 0.0, -0.2];
    let config_rgb = vec![0.55f32, 0.25, 0.8, 0.1, 0.8, 0.02, 0.05, 0.9, 0.9];
    let config = dir.join("config.npy");
    write_array(&config, &[3, 3], &config_rgb).unwrap();
    CompareCase { values, positions, volume, config: s(&config).into(), reference_rgb, config_rgb }
}

fn de_of(case: &CompareCase, row: usize) -> f64 {
    let rgb = |v: &[f32]| -> [f64; 3] { std::array::from_fn(|c| v[3 * row + c] as f64) };
    delta_e2000_linear_rgb(rgb(&case.reference_rgb), rgb(&case.config_rgb))
}

#[test]
fn compare_figure_is_large_and_its_maps_match_the_colour_bar() {
    let dir = tempfile::tempdir().unwrap();
    let case = compare_case(dir.path());
    let out = dir.path().join("compare.png");
    let (reference, config) = (format!("D Monte Carlo={}", case.values), format!("A box={}", case.config));
    let args = [
        "compare",
        "--positions",
        &case.positions,
        "--shape-like",
        &case.volume,
        "--reference",
        &reference,
        "--config",
        &config,
        "--title",
        "tiny",
    ];
    let img = picture(&args, &out);
    // The same figure through the library gives the layout.
    let labelled = |l: &str, p: &str| Labelled { label: l.into(), path: p.into() };
    let options = CompareOptions { title: Some("tiny".into()), ..CompareOptions::default() };
    let fig = figures::compare(
        Path::new(&case.positions),
        Path::new(&case.volume),
        Some(&labelled("D Monte Carlo", &case.values)),
        &[labelled("A box", &case.config)],
        &options,
    )
    .unwrap();
    assert_eq!(img, fig.image, "the tool draws what the library draws");
    let l = &fig.layout;
    assert_eq!((img.width, img.height), (l.width, l.height));
    // 2 × 2 square pixels from +z, enlarged 200× to the 400 px minimum, nearest neighbour.
    assert_eq!(l.factor, 200);
    assert_eq!((l.appearance.len(), l.delta_e.len()), (2, 1));
    for r in l.appearance.iter().chain(&l.delta_e) {
        assert_eq!((r.width, r.height), (400, 400));
    }
    assert!(img.width >= 2 * 400 && img.height >= 2 * 400);
    // Native pixel (col, row) of a panel: its centre in the enlarged view.
    let at = |r: &figures::Rect, col: usize, row: usize| img.get(r.x + 200 * col + 100, r.y + 200 * row + 100);
    let corner = |r: &figures::Rect, col: usize, row: usize| img.get(r.x + 200 * col + 199, r.y + 200 * row);
    // Appearance: config A first, D last, as `picture surface` draws them.
    let (a, d, map) = (&l.appearance[0], &l.appearance[1], &l.delta_e[0]);
    assert_eq!((at(d, 0, 1), corner(d, 0, 1), at(d, 1, 0), at(d, 0, 0)), (FIRST, FIRST, THIRD, GREY));
    assert_eq!(at(a, 0, 1), [printvol::metrics::color::linear_to_srgb8(0.55), 137, 231]);
    // The map: voxel (2, 0, 0) at ΔE ≈ 4–9 has the colour of the colour bar at that value.
    let de = de_of(&case, 0);
    assert!(de > 2.0 && de < 9.0, "ΔE2000 of the test voxel is {de}");
    let bar = l.bar.expect("a colour bar");
    let on_map = at(map, 0, 1);
    assert_eq!(on_map, de_colour(de, 10.0));
    let on_bar = img.get(bar.x + bar.width / 2, l.bar_row(de).unwrap());
    assert!(
        on_map.iter().zip(on_bar).all(|(&m, b)| (m as i32 - b as i32).abs() <= 2),
        "map {on_map:?} against bar {on_bar:?} at ΔE {de}"
    );
    // (0, 1, 1) is far off: clamped to the top of the bar; no voxel: grey.
    assert!(de_of(&case, 2) > 10.0);
    assert_eq!(at(map, 1, 0), img.get(bar.x + bar.width / 2, bar.y));
    assert_eq!(at(map, 1, 0), viridis(1.0));
    assert_eq!((at(map, 0, 0), at(map, 1, 1)), (GREY, GREY));
    // Without a reference only the appearance row is drawn.
    let only =
        picture(&["compare", "--positions", &case.positions, "--shape-like", &case.volume, "--config", &config], &out);
    assert!(only.width >= 400 && only.height >= 400 && only.height < img.height - 400);
}

#[test]
fn sides_figure_has_a_row_per_config_and_a_column_per_side() {
    let dir = tempfile::tempdir().unwrap();
    let case = compare_case(dir.path());
    let out = dir.path().join("sides.png");
    let (d, a) = (format!("D={}", case.values), format!("A={}", case.config));
    let base = ["sides", "--positions", &case.positions, "--shape-like", &case.volume, "--config", &d, "--config", &a];
    let img = picture(&[&base[..], &["--sides", "+x,-x,+z", "--min-size", "30"]].concat(), &out);
    let configs = [Labelled::parse(&d).unwrap(), Labelled::parse(&a).unwrap()];
    let sides: Vec<_> = ["+x", "-x", "+z"].iter().map(|s| s.parse().unwrap()).collect();
    let fig = figures::sides(Path::new(&case.positions), Path::new(&case.volume), &configs, &sides, 30, None).unwrap();
    assert_eq!(img, fig.image);
    let l = &fig.layout;
    // Cubic 0.1 mm voxels; the longest view (3 voxels of z from ±x) is enlarged 10× to 30 px.
    assert_eq!(l.factor, 10);
    assert!((l.pixel_mm - 0.01).abs() < 1e-12);
    assert_eq!(l.panels.len(), 2);
    let sizes: Vec<(usize, usize)> = l.panels[0].iter().map(|r| (r.width, r.height)).collect();
    assert_eq!(sizes, [(20, 30), (20, 30), (20, 20)]);
    // From +x (y right, z up) the top-left voxel is (2, 0, 0); from +z it is bottom-left.
    let px = |r: &figures::Rect, col: usize, row: usize| img.get(r.x + 10 * col + 5, r.y + 10 * row + 5);
    assert_eq!(px(&l.panels[0][0], 0, 0), FIRST);
    assert_eq!(px(&l.panels[0][2], 0, 1), FIRST);
    assert_eq!(px(&l.panels[1][2], 1, 0), srgb(&case.config_rgb[6..9]));
    // The default sides: ±x, ±y, +z.
    let all = picture(&base, &out);
    assert!(all.width > img.width);
}

/// `make report`'s path for the figures: out/<v>/compare.png and sides.png, drawn by `picture`,
/// copied by `report` to the images folder and shown in REPORT.md with the ΔE map's explanation.
#[test]
fn report_shows_the_compare_and_sides_figures() {
    let dir = tempfile::tempdir().unwrap();
    let case = compare_case(dir.path());
    let v = dir.path().join("out/sphere5mm9");
    for (c, values) in [("a", &case.config), ("d", &case.values)] {
        let d = v.join(format!("config-{c}"));
        std::fs::create_dir_all(&d).unwrap();
        std::fs::copy(values, d.join("appearance.npy")).unwrap();
        std::fs::copy(&case.positions, d.join("positions.npy")).unwrap();
        let stage = serde_json::json!({"stage": "x", "seconds": 1.0, "peak_mib": 1.0, "command": "x"});
        let log = serde_json::json!({"volume": case.volume, "quality": "draft", "stages": [stage]});
        std::fs::write(d.join("log.json"), log.to_string()).unwrap();
    }
    run_ok(
        env!("CARGO_BIN_EXE_compare"),
        &["--dir", s(&v), "--name", "sphere5mm9", "--quiet", "-o", s(&v.join("compare"))],
    );
    let (d, a) = (format!("D Monte Carlo={}", case.values), format!("A box={}", case.config));
    let common = ["--positions", &case.positions, "--shape-like", &case.volume];
    let compare_png = v.join("compare.png");
    picture(&[&["compare"][..], &common, &["--reference", &d, "--config", &a]].concat(), &compare_png);
    picture(&[&["sides"][..], &common, &["--config", &d, "--config", &a]].concat(), &v.join("sides.png"));
    let (images, report) = (dir.path().join("docs/report"), dir.path().join("REPORT.md"));
    let out = s(&dir.path().join("out")).to_string();
    run_ok(
        env!("CARGO_BIN_EXE_report"),
        &["--out", &out, "--volumes", "sphere5mm9", "--images-dir", s(&images), "--quiet", "-o", s(&report)],
    );
    let md = std::fs::read_to_string(&report).unwrap();
    assert!(md.contains(printvol::evaluation::summary::PICTURES_EXPLANATION), "{md}");
    assert!(md.contains("](docs/report/sphere5mm9-compare.png)"), "{md}");
    assert!(md.contains("](docs/report/sphere5mm9-sides.png)"), "{md}");
    assert_eq!(
        std::fs::read(images.join("sphere5mm9-sides.png")).unwrap(),
        std::fs::read(v.join("sides.png")).unwrap()
    );
    assert_eq!(read_png(&images.join("sphere5mm9-compare.png")).unwrap(), read_png(&compare_png).unwrap());
}

fn srgb(rgb: &[f32]) -> [u8; 3] {
    std::array::from_fn(|c| printvol::metrics::color::linear_to_srgb8(rgb[c] as f64))
}

#[test]
fn compare_and_sides_fail_with_exit_1_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let case = compare_case(d);
    let out = d.join("out.png");
    let short = d.join("short.npy");
    write_array(&short, &[2, 3], &[0.5f32; 6]).unwrap();
    let nan = d.join("nan.npy");
    common::write_f32_npy_unchecked(&nan, &[3, 3], &[0.5f32, f32::NAN, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5, 0.5]);
    let far = d.join("far.npy");
    write_array(&far, &[3, 3], &[3i32, 0, 0, 0, 0, 0, 0, 0, 0]).unwrap();
    let spec = |label: &str, p: &Path| format!("{label}={}", s(p));
    let (reference, config) = (format!("D={}", case.values), format!("A={}", case.config));
    let gone = spec("A", &d.join("gone.npy"));
    let (short_spec, nan_spec) = (spec("B", &short), spec("B", &nan));
    let common = ["--positions", case.positions.as_str(), "--shape-like", case.volume.as_str()];
    let with = |sub: &'static str, extra: Vec<&str>| -> Vec<String> {
        [vec![sub], common.to_vec(), extra].concat().into_iter().map(String::from).collect()
    };
    let far_positions = ["--positions", s(&far), "--shape-like", &case.volume, "--config", &config];
    let cases: Vec<(Vec<String>, &str)> = vec![
        (with("compare", vec!["--reference", &reference, "--config", &gone]), "gone.npy"),
        (with("compare", vec!["--reference", &gone, "--config", &config]), "gone.npy"),
        (with("compare", vec!["--reference", &reference, "--config", &short_spec]), "short.npy"),
        (with("compare", vec!["--reference", &reference, "--config", &nan_spec]), "nan.npy"),
        (with("compare", vec!["--reference", &reference, "--config", "A box"]), "LABEL=PATH"),
        (with("compare", vec!["--reference", &reference, "--config", &config, "--de-max", "0"]), "--de-max"),
        (with("compare", vec![]), "--config"),
        (["compare"].iter().chain(&far_positions).map(|a| a.to_string()).collect(), "far.npy"),
        (
            ["compare", "--positions", &case.positions, "--shape-like", s(&d.join("novol.npy")), "--config", &config]
                .map(String::from)
                .to_vec(),
            "novol.npy",
        ),
        (with("sides", vec!["--config", &config, "--config", &short_spec]), "short.npy"),
        (with("sides", vec!["--config", &gone]), "gone.npy"),
    ];
    for (mut args, needle) in cases {
        args.extend(["-o".into(), s(&out).into()]);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        assert_fails_cleanly(EXE, &args, needle, Some(&out));
        let code = common::run_tool(EXE, &args).status.code();
        assert_eq!(code, Some(1), "{args:?} should exit 1");
    }
}

// ---------------------------------------------------------------------------------------------
// bad input
// ---------------------------------------------------------------------------------------------

#[test]
fn bad_input_fails_cleanly_without_output() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let out = d.join("out.png");
    let (values, positions, volume) = surface_case(d);
    let far = d.join("far.npy");
    write_array(&far, &[1, 3], &[3i32, 0, 0]).unwrap();
    let short = d.join("short.npy");
    write_array(&short, &[2, 3], &[0.5f32; 6]).unwrap();
    let odd = d.join("odd.npy");
    Volume::new([1, 1, 2], vec![WHITE, 9], [0.1; 3]).save(&odd, None).unwrap();
    let pyramid = d.join("pyr.npy");
    write_array(&pyramid, &[3, 9, 1, 1, 1, 2], &[1.0f32; 54]).unwrap();
    let other = d.join("other.npy");
    write_array(&other, &[3, 9, 1, 1, 2, 2], &[1.0f32; 108]).unwrap();
    let log = d.join("log.jsonl");
    std::fs::write(&log, "{\"epoch\": 1, \"loss\": 0.5}\nnot json\n").unwrap();
    let no_field = d.join("nofield.jsonl");
    std::fs::write(&no_field, "{\"epoch\": 1, \"loss\": 0.5}\n").unwrap();
    let png = d.join("a.png");
    write_png(&png, &Rgb8::new(2, 2, [0; 3])).unwrap();
    let (none, gone) = (d.join("none.npy"), d.join("gone.png"));
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["surface", "--values", &values, "--positions", s(&far), "--shape-like", &volume], "far.npy"),
        (vec!["surface", "--values", s(&short), "--positions", &positions, "--shape-like", &volume], "short.npy"),
        (vec!["surface", "--values", &values, "--positions", &positions, "--shape-like", s(&none)], "none.npy"),
        (
            vec!["surface", "--values", &values, "--positions", &positions, "--shape-like", &volume, "--axis", "+w"],
            "+w",
        ),
        (vec!["slice", "--volume", &volume, "--axis", "z", "--index", "3"], "slice index 3"),
        (vec!["slice", "--volume", s(&odd), "--axis", "z", "--index", "0"], "label 9"),
        (vec!["slice", "--pyramid", s(&pyramid), "--channel", "3", "--index", "0"], "channel 3"),
        (vec!["slice", "--pyramid", &positions, "--index", "0"], "positions.npy"),
        (vec!["scatter", "--target", s(&pyramid), "--prediction", s(&other)], "other.npy"),
        (vec!["scatter", "--target", &values, "--prediction", &values], "pyramid"),
        (vec!["scatter", "--target", s(&pyramid), "--prediction", s(&pyramid), "--level", "9"], "level 9"),
        (vec!["curves", "--log", s(&log), "--y", "loss"], "line 2"),
        (vec!["curves", "--log", s(&no_field), "--y", "psnr"], "psnr"),
        (vec!["panel", "--label", "A", "--image", s(&png), "--image", s(&png)], "label"),
        (vec!["panel", "--label", "A", "--image", s(&gone)], "gone.png"),
    ];
    for (mut args, needle) in cases {
        args.extend(["-o", s(&out)]);
        assert_fails_cleanly(EXE, &args, needle, Some(&out));
    }
}

#[test]
fn every_subcommand_answers_help() {
    for sub in ["surface", "slice", "scatter", "curves", "panel", "compare", "sides"] {
        let out = run_ok(EXE, &[sub, "--help"]);
        assert!(String::from_utf8_lossy(&out.stdout).contains("--output"), "{sub} --help");
    }
    run_ok(EXE, &["--help"]);
}
