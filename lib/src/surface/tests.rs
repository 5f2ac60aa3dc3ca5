use super::normals::unit_outward;
use super::*;
use crate::materials::{TRANSPARENT, WHITE};
use crate::volume::PRINTER_VOXEL_MM_XYZ;

/// A volume of `shape` whose voxel (z, y, x) is material where `solid` says so.
fn voxelise(shape: [usize; 3], voxel_xyz: [f64; 3], solid: impl Fn(usize, usize, usize) -> bool) -> Volume {
    let mut labels = vec![AIR; shape.iter().product()];
    for z in 0..shape[0] {
        for y in 0..shape[1] {
            for x in 0..shape[2] {
                if solid(z, y, x) {
                    labels[(z * shape[1] + y) * shape[2] + x] = WHITE;
                }
            }
        }
    }
    Volume::new(shape, labels, voxel_xyz)
}

fn inside(v: usize, lo: usize, hi: usize) -> bool {
    (lo..hi).contains(&v)
}

#[test]
fn face_bits_follow_the_pipeline_convention() {
    let names: Vec<_> = Face::ALL.iter().map(|f| (f.name(), f.bit(), f.axis(), f.positive())).collect();
    assert_eq!(
        names,
        [
            ("-z", 1, 0, false),
            ("+z", 2, 0, true),
            ("-y", 4, 1, false),
            ("+y", 8, 1, true),
            ("-x", 16, 2, false),
            ("+x", 32, 2, true)
        ]
    );
    assert_eq!(Face::new(1, true), Face::ALL[3]);
    assert_eq!(Face::ALL[5].normal(), [0.0, 0.0, 1.0]);
}

#[test]
fn face_lists_parse_and_print() {
    assert_eq!("+z".parse::<FaceSet>().unwrap(), FaceSet(0b10));
    assert_eq!(" -z, +x ".parse::<FaceSet>().unwrap(), FaceSet(0b10_0001));
    assert_eq!("\u{2212}y".parse::<FaceSet>().unwrap(), FaceSet(0b100));
    assert_eq!("all".parse::<FaceSet>().unwrap(), FaceSet::ALL);
    assert_eq!(FaceSet::ALL.to_string(), "-z,+z,-y,+y,-x,+x");
    let err = "+z,up".parse::<FaceSet>().unwrap_err();
    assert!(err.contains("'up'"), "{err}");
    assert!("".parse::<FaceSet>().is_err());
    assert_eq!("raymarch".parse::<Method>().unwrap(), Method::Raymarch);
    assert!("rays".parse::<Method>().is_err());
}

#[test]
fn a_closed_cavity_is_not_exterior() {
    // A 5³ shell of material around one air voxel, inside a 7³ array.
    let volume =
        voxelise([7, 7, 7], [0.1; 3], |z, y, x| [z, y, x].iter().all(|&v| inside(v, 1, 6)) && [z, y, x] != [3, 3, 3]);
    let exterior = exterior_air(&volume);
    assert!(!exterior[volume.index(3, 3, 3)]);
    assert!(exterior[volume.index(0, 0, 0)] && exterior[volume.index(6, 3, 3)]);
    assert_eq!(exterior.iter().filter(|&&e| e).count(), 7 * 7 * 7 - 5 * 5 * 5);
    // The surface is the outer shell only: 5³ − 3³ voxels.
    let masks = exposed_by_flood(&volume, FaceSet::ALL);
    assert_eq!(masks.iter().filter(|&&m| m != 0).count(), 125 - 27);
    assert_eq!(masks[volume.index(2, 3, 3)], 0, "the cavity's wall is not visible");
}

#[test]
fn faces_on_the_array_boundary_are_exposed_and_every_label_but_air_is_material() {
    // A 2 × 3 × 4 block filling the whole array, of transparent material.
    let volume = Volume::filled([2, 3, 4], TRANSPARENT, [0.1; 3]);
    let surface = find(&volume, &Options::default()).unwrap();
    assert_eq!(surface.len(), 24);
    assert_eq!(surface.face_counts(), [12, 12, 8, 8, 6, 6]);
    assert_eq!(surface.positions[0], [0, 0, 0]);
    assert_eq!(surface.positions[23], [1, 2, 3]);
    assert_eq!(surface.faces[0], 0b01_0101);
}

#[test]
fn raymarch_misses_faces_that_only_a_tunnel_reaches() {
    // A 9³ cube (in an 11³ array) with an L-shaped tunnel at y = 5: a shaft down from the top at
    // x = 5 to z = 3, then an arm along +x out of the far side. Exterior air fills the tunnel.
    let tunnel =
        |z: usize, y: usize, x: usize| y == 5 && ((x == 5 && inside(z, 3, 10)) || (z == 3 && inside(x, 5, 11)));
    let volume =
        voxelise([11, 11, 11], [0.1; 3], |z, y, x| [z, y, x].iter().all(|&v| inside(v, 1, 10)) && !tunnel(z, y, x));
    let flood = exposed_by_flood(&volume, FaceSet::ALL);
    let rays = exposed_by_raymarch(&volume, FaceSet::ALL);
    assert!(flood.iter().zip(&rays).all(|(&f, &r)| r & !f == 0), "raymarch faces must be flood faces");
    let [up, side] = [Face::new(0, true).bit(), Face::new(1, true).bit()];
    // Rays along the tunnel's own axes reach its ends: the shaft's floor, seen from +z.
    assert_ne!(rays[volume.index(2, 5, 5)] & up, 0);
    // The arm's side walls face +y, and every +y ray is stopped by the cube's outer wall first.
    for x in 5..10 {
        let wall = volume.index(3, 4, x);
        assert_ne!(flood[wall] & side, 0, "flood sees the arm's side wall at x = {x}");
        assert_eq!(rays[wall] & side, 0, "no ray reaches the arm's side wall at x = {x}");
    }
}

#[test]
fn a_tilted_plane_gets_its_normal_with_anisotropic_voxels() {
    // Material below the plane n·p = d (p in mm, z y x), printer voxels, σ = 0.1 mm.
    let [hx, hy, hz] = PRINTER_VOXEL_MM_XYZ;
    let raw: [f64; 3] = [0.8, -0.35, 0.5];
    let len = (raw[0] * raw[0] + raw[1] * raw[1] + raw[2] * raw[2]).sqrt();
    let n = raw.map(|c| c / len);
    let shape = [60, 30, 60];
    let centre = |i: usize, h: f64| (i as f64 + 0.5) * h;
    let d = n[0] * 30.0 * hz + n[1] * 15.0 * hy + n[2] * 30.0 * hx;
    let volume = voxelise(shape, PRINTER_VOXEL_MM_XYZ, |z, y, x| {
        n[0] * centre(z, hz) + n[1] * centre(y, hy) + n[2] * centre(x, hx) < d
    });
    let surface = find(&volume, &Options::default()).unwrap();
    // Only voxels whose smoothing window (4σ) stays inside the array see the plane alone.
    let margin = |i: i32, size: usize, h: f64| {
        let r = (4.0 * DEFAULT_NORMAL_SIGMA_MM / h).ceil() as i32 + 1;
        i >= r && i < size as i32 - r
    };
    let mut worst: f64 = 0.0;
    let mut checked = 0;
    for (p, m) in surface.positions.iter().zip(&surface.normals) {
        if margin(p[0], shape[0], hz) && margin(p[1], shape[1], hy) && margin(p[2], shape[2], hx) {
            let cos: f64 = (0..3).map(|a| m[a] as f64 * n[a]).sum();
            worst = worst.max(cos.clamp(-1.0, 1.0).acos().to_degrees());
            checked += 1;
        }
    }
    assert!(checked > 200, "only {checked} voxels checked");
    assert!(worst < 3.0, "worst normal error {worst:.2}° on a plane");
}

#[test]
fn a_slab_top_has_the_exact_axis_normal() {
    let volume =
        voxelise([8, 20, 20], PRINTER_VOXEL_MM_XYZ, |z, y, x| inside(z, 1, 5) && inside(y, 1, 19) && inside(x, 1, 19));
    let surface = find(&volume, &Options { faces: "+z".parse().unwrap(), ..Options::default() }).unwrap();
    assert_eq!(surface.len(), 18 * 18);
    assert!(surface.faces.iter().all(|&m| m == Face::ALL[1].bit()));
    let centre = surface.positions.iter().position(|p| *p == [4, 10, 10]).unwrap();
    let m = surface.normals[centre];
    assert!(m[0] > 0.99 && m[1].abs() < 0.1 && m[2].abs() < 0.1, "{m:?}");
}

#[test]
fn a_vanishing_gradient_falls_back_to_the_exposed_faces() {
    let zero = [0.0; 3];
    let s = std::f32::consts::FRAC_1_SQRT_2;
    let close = |a: [f32; 3], b: [f32; 3]| (0..3).all(|i| (a[i] - b[i]).abs() < 1e-6);
    assert!(close(unit_outward(&zero, 0b10_0010, 0.1), [s, 0.0, s]));
    // Opposite faces cancel: the first exposed face wins.
    assert_eq!(unit_outward(&zero, 0b11_0000, 0.1), [0.0, 0.0, -1.0]);
    // A real gradient points inwards; the normal is its negative.
    assert!(close(unit_outward(&[0.0, -4.0, 0.0], 0b11_0000, 0.1), [0.0, 1.0, 0.0]));
    // An isolated voxel is symmetric: its blurred gradient vanishes at its centre.
    let volume = voxelise([3, 3, 3], [0.1; 3], |z, y, x| [z, y, x] == [1, 1, 1]);
    let surface = find(&volume, &Options::default()).unwrap();
    assert_eq!((surface.len(), surface.faces[0]), (1, 0b11_1111));
    assert_eq!(surface.normals[0], [-1.0, 0.0, 0.0]);
}

#[test]
fn a_non_positive_sigma_is_refused() {
    let volume = Volume::filled([2, 2, 2], WHITE, [0.1; 3]);
    for sigma in [0.0, -1.0, f64::NAN] {
        let err = find(&volume, &Options { normal_sigma_mm: sigma, ..Options::default() }).unwrap_err();
        assert!(err.to_string().contains("SD"), "{err}");
    }
}

#[test]
fn save_into_a_missing_folder_fails_and_writes_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let surface = find(&Volume::filled([1, 1, 1], WHITE, [0.1; 3]), &Options::default()).unwrap();
    let missing = dir.path().join("missing");
    let err = surface.save(&missing).unwrap_err().to_string();
    assert!(err.contains("missing"), "{err}");
    assert!(!missing.exists());
    surface.save(dir.path()).unwrap();
    let faces = npy::read_array::<u8>(&dir.path().join(FACES_FILE)).unwrap();
    assert_eq!((faces.shape, faces.data), (vec![1], vec![0b11_1111]));
}

#[test]
fn normals_blurred_in_slabs_of_z_layers_equal_the_whole_volume_s_bit_for_bit() {
    // A lumpy solid whose surface reaches every z layer; slabs of 1 plane's worth of memory force
    // the smallest slabs (2·halo + 1 layers, one output layer each), 0 bytes one slab per layer.
    let volume = voxelise([70, 14, 18], PRINTER_VOXEL_MM_XYZ, |z, y, x| {
        (z * 7 + y * 3 + x * 5) % 11 < 6 || (z / 9 + x / 4) % 3 == 0
    });
    let surface = find(&volume, &Options::default()).unwrap();
    assert!(surface.len() > 500);
    let whole = super::normals::normals_in_slabs(
        &volume,
        &surface.positions,
        &surface.faces,
        DEFAULT_NORMAL_SIGMA_MM,
        usize::MAX / 2,
    )
    .unwrap();
    for slab_bytes in [0, 14 * 18 * 24 * 10] {
        let slabs = super::normals::normals_in_slabs(
            &volume,
            &surface.positions,
            &surface.faces,
            DEFAULT_NORMAL_SIGMA_MM,
            slab_bytes,
        )
        .unwrap();
        let same = whole.iter().zip(&slabs).all(|(a, b)| a.map(f32::to_bits) == b.map(f32::to_bits));
        assert!(same, "slabs of {slab_bytes} bytes give other normals");
    }
    assert!(whole.iter().zip(&surface.normals).all(|(a, b)| a.map(f32::to_bits) == b.map(f32::to_bits)));
}
