//! # selfsense-meshconv
//!
//! Converts Rethink Robotics' Baxter visual meshes (the Collada and STL
//! files of `baxter_description` and `rethink_ee_description`) into
//! selfsense's mesh asset, `assets/robot/baxter-meshes.bin`
//! ([`selfsense_body::meshes::MeshAsset`]). A developer runs it once
//! (`scripts/convert-meshes`) and commits what it writes; the same input
//! gives the same bytes.
//!
//! ```text
//! selfsense-meshconv --reference ../shared/reference --output assets/robot/baxter-meshes.bin
//! ```
//!
//! Each visual mesh is placed on the link of our robot model it belongs to
//! ([`placement`]), read by material ([`collada`], or `stl_io` for the
//! torso's STL), welded and simplified by meshoptimizer to within
//! `--error-mm` of the original surface, its normals made again with
//! creases, and written one piece per link and material with its diffuse
//! colour in sRGB. `--compare` renders the robot from the head camera at
//! 1280×720 with the meshes before and after simplification and prints how
//! many pixels differ.

mod affine;
mod collada;
mod placement;
mod simplify;

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Parser;
use selfsense_body::RobotModel;
use selfsense_body::camera::{CameraModel, Eye};
use selfsense_body::math::{Pose, Vec3};
use selfsense_body::meshes::{MeshAsset, MeshPiece, mesh_shapes};
use selfsense_body::probe::{Lighting, UNCOUNTED_ID, draw_robot};
use selfsense_body::raster::{Intrinsics, Target};
use selfsense_body::rng::Rng;

use crate::simplify::TriMesh;

/// Baxter's torso is dark grey; its STL carries no colour.
const TORSO_SRGB: [u8; 3] = [58, 60, 64];

/// Converts Baxter's visual meshes into selfsense's mesh asset.
#[derive(Parser)]
#[command(version, about)]
struct Args {
    /// The reference directory: `baxter.urdf`, the gripper xacros and
    /// `meshes/` (`baxter_description` 1.2.0, `rethink_ee_description`).
    #[arg(long, value_name = "DIR")]
    reference: PathBuf,
    /// Where to write the asset.
    #[arg(
        long,
        value_name = "FILE",
        default_value = "assets/robot/baxter-meshes.bin"
    )]
    output: PathBuf,
    /// Largest distance of the simplified surface from the original, mm.
    #[arg(long, default_value_t = 1.0)]
    error_mm: f64,
    /// Faces meeting at a larger angle keep a hard edge, degrees.
    #[arg(long, default_value_t = 40.0)]
    crease_deg: f64,
    /// Also render the robot before and after simplification from the head
    /// camera (1280×720, left eye) in this many poses and print the pixels
    /// that differ.
    #[arg(long, value_name = "POSES")]
    compare: Option<usize>,
}

fn main() -> std::process::ExitCode {
    match run(&Args::parse()) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("selfsense-meshconv: {e:#}");
            std::process::ExitCode::FAILURE
        }
    }
}

/// Linear 0..1 (a Collada diffuse colour) to 8-bit sRGB.
fn srgb(linear: f32) -> u8 {
    let c = f64::from(linear).clamp(0.0, 1.0);
    let s = if c <= 0.003_130_8 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    };
    (s * 255.0).round() as u8
}

/// One material of one mesh file, placed on a link, before simplification.
struct Placed {
    link: String,
    material: String,
    color: [u8; 3],
    file: String,
    mesh: TriMesh,
    /// Positions this material shares with another of the same file.
    seams: BTreeSet<[u64; 3]>,
}

fn read_stl(path: &Path) -> Result<TriMesh> {
    let mut file = std::io::BufReader::new(
        std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?,
    );
    let stl =
        stl_io::read_stl(&mut file).with_context(|| format!("reading STL {}", path.display()))?;
    let positions: Vec<[f64; 3]> = stl.vertices.iter().map(|v| v.0.map(f64::from)).collect();
    let mut triangles = Vec::with_capacity(stl.faces.len());
    for face in &stl.faces {
        if face.vertices.iter().any(|&i| i >= positions.len()) {
            bail!("{}: a face names a vertex past the last", path.display());
        }
        triangles.push(face.vertices.map(|i| i as u32));
    }
    Ok(TriMesh {
        positions,
        triangles,
    })
}

fn placed_meshes(reference: &Path, model: &RobotModel) -> Result<Vec<Placed>> {
    let (visuals, skipped) = placement::visuals(reference, model)?;
    for s in &skipped {
        eprintln!("left out: {s}");
    }
    let mut out = Vec::new();
    for v in &visuals {
        let file = v
            .file
            .strip_prefix(reference)
            .unwrap_or(&v.file)
            .display()
            .to_string();
        eprintln!("{file} → {} ({})", v.link, v.from);
        let flip = v.link_from_mesh.determinant() < 0.0;
        let surfaces = if v
            .file
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("stl"))
        {
            vec![(String::from("dark_grey"), TORSO_SRGB, read_stl(&v.file)?)]
        } else {
            collada::read(&v.file)?
                .into_iter()
                .map(|s| {
                    (
                        s.material,
                        s.diffuse.map(srgb),
                        TriMesh {
                            positions: s.positions,
                            triangles: s.triangles,
                        },
                    )
                })
                .collect()
        };
        let first = out.len();
        for (material, color, mesh) in surfaces {
            let positions = mesh
                .positions
                .iter()
                .map(|p| v.link_from_mesh.point(*p))
                .collect();
            let triangles = mesh
                .triangles
                .iter()
                .map(|t| if flip { [t[0], t[2], t[1]] } else { *t })
                .collect();
            out.push(Placed {
                link: v.link.clone(),
                material,
                color,
                file: file.clone(),
                mesh: TriMesh {
                    positions,
                    triangles,
                }
                .welded(),
                seams: BTreeSet::new(),
            });
        }
        let mut users: BTreeMap<[u64; 3], usize> = BTreeMap::new();
        for p in &out[first..] {
            for q in &p.mesh.positions {
                *users.entry(q.map(f64::to_bits)).or_default() += 1;
            }
        }
        let seams: BTreeSet<[u64; 3]> = users
            .into_iter()
            .filter(|(_, n)| *n > 1)
            .map(|(k, _)| k)
            .collect();
        for p in &mut out[first..] {
            p.seams.clone_from(&seams);
        }
    }
    // One piece per link and material: the same material of two files on
    // one link (none in Baxter's set) would be merged here.
    let order: BTreeMap<(usize, String, String), usize> = out
        .iter()
        .enumerate()
        .map(|(i, p)| {
            (
                (
                    model.link(&p.link).unwrap_or(usize::MAX),
                    p.file.clone(),
                    p.material.clone(),
                ),
                i,
            )
        })
        .collect();
    let mut sorted: Vec<Option<Placed>> = out.into_iter().map(Some).collect();
    Ok(order.values().filter_map(|&i| sorted[i].take()).collect())
}

fn piece(p: &Placed, mesh: &TriMesh, crease_deg: f64) -> Result<MeshPiece> {
    let simplify::Shaded {
        positions,
        normals,
        triangles,
    } = mesh.shaded(crease_deg);
    let v = |a: &[f64; 3]| Vec3::new(a[0], a[1], a[2]);
    // The material's name in the file is per file ("Material_001"): the
    // piece's name says which file it came from.
    let stem = Path::new(&p.file)
        .file_stem()
        .map_or_else(String::new, |s| s.to_string_lossy().into_owned());
    MeshPiece::new(
        &p.link,
        &format!("{stem}/{}", p.material),
        p.color,
        &positions.iter().map(v).collect::<Vec<_>>(),
        &normals.iter().map(v).collect::<Vec<_>>(),
        triangles,
    )
    .with_context(|| format!("{} on {}", p.file, p.link))
}

fn run(args: &Args) -> Result<()> {
    if !(args.error_mm.is_finite() && args.error_mm > 0.0) {
        bail!(
            "--error-mm {} is not a positive number of millimetres",
            args.error_mm
        );
    }
    let model = RobotModel::baxter()?;
    let placed = placed_meshes(&args.reference, &model)?;
    let mut full = Vec::new();
    let mut simple = Vec::new();
    println!("| link | piece | sRGB | triangles | simplified |");
    println!("|---|---|---|---|---|");
    let (mut before, mut after) = (0, 0);
    for p in &placed {
        let reduced = p.mesh.simplified(args.error_mm / 1000.0, &p.seams);
        let piece_full = piece(p, &p.mesh, args.crease_deg)?;
        let piece_simple = piece(p, &reduced, args.crease_deg)?;
        println!(
            "| {} | {} | {:?} | {} | {} |",
            p.link,
            piece_simple.material(),
            p.color,
            piece_full.triangle_count(),
            piece_simple.triangle_count()
        );
        before += piece_full.triangle_count();
        after += piece_simple.triangle_count();
        full.push(piece_full);
        simple.push(piece_simple);
    }
    println!("| all | {} pieces | | {before} | {after} |", simple.len());
    let asset = MeshAsset::new(simple)?;
    let bytes = asset.to_bytes();
    if MeshAsset::from_bytes(&bytes)? != asset {
        bail!("the asset does not read back as written");
    }
    if let Some(poses) = args.compare {
        compare(&model, &MeshAsset::new(full)?, &asset, poses)?;
    }
    std::fs::write(&args.output, &bytes)
        .with_context(|| format!("writing {}", args.output.display()))?;
    eprintln!(
        "wrote {} ({} bytes, {after} triangles)",
        args.output.display(),
        bytes.len()
    );
    Ok(())
}

/// Renders `full` and `simple` from the head camera in `poses` poses (the
/// rest pose, then random joint values within the limits) and prints the
/// pixels whose id or colour differ.
fn compare(model: &RobotModel, full: &MeshAsset, simple: &MeshAsset, poses: usize) -> Result<()> {
    let camera = CameraModel::zed()?;
    let intrinsics = Intrinsics {
        fx: camera.fx,
        fy: camera.fy,
        cx: camera.cx,
        cy: camera.cy,
    };
    let rest = model.forward(&model.zero_positions());
    let camera_from_base = camera.base_from_eye(model, &rest, Eye::Left)?.inverse();
    let lighting = Lighting {
        ambient: 0.45,
        key_intensity: 0.7,
        key: camera_from_base.transform_vector(Vec3::new(0.3, 0.2, 1.0).normalized()),
    };
    let shapes = [mesh_shapes(model, full)?, mesh_shapes(model, simple)?];
    let mut rng = Rng::new(7, 0x3E5);
    let (w, h) = (camera.width as usize, camera.height as usize);
    let (mut robot_px, mut id_diff, mut colour_diff, mut uncounted) =
        (0usize, 0usize, 0usize, 0usize);
    for k in 0..poses {
        let mut q = model.zero_positions();
        if k > 0 {
            for (j, joint) in model.joints().iter().enumerate() {
                if joint.lower < joint.upper {
                    q[j] = rng.range(joint.lower, joint.upper);
                }
            }
        }
        let links: Vec<Pose> = model.forward(&q);
        let targets: Vec<Target> = shapes
            .iter()
            .map(|s| {
                let mut t = Target::new(w, h);
                draw_robot(
                    &mut t,
                    &intrinsics,
                    s,
                    &camera_from_base,
                    &links,
                    Some(&lighting),
                );
                t
            })
            .collect();
        for i in 0..w * h {
            let (a, b) = (targets[0].ids[i], targets[1].ids[i]);
            if a != 0 || b != 0 {
                robot_px += 1;
            }
            if b == UNCOUNTED_ID {
                uncounted += 1;
            }
            if a != b {
                id_diff += 1;
            } else if a != 0 {
                let d = (0..3)
                    .map(|c| (targets[0].color[i][c] - targets[1].color[i][c]).abs())
                    .fold(0.0, f32::max);
                if d > 8.0 {
                    colour_diff += 1;
                }
            }
        }
    }
    println!(
        "\ncompared in {poses} poses at {w}×{h}: {robot_px} robot pixels; {id_diff} ({:.2} %) change part, {colour_diff} ({:.2} %) change colour by more than 8 levels",
        100.0 * id_diff as f64 / robot_px.max(1) as f64,
        100.0 * colour_diff as f64 / robot_px.max(1) as f64
    );
    println!("{uncounted} pixels show links of no part (the torso)");
    Ok(())
}
