//! The robot alone, rendered small and fast: which pixels each part covers
//! for a camera and a set of link poses. The automatic labeller and the
//! simulator's goal sampler count them; the simulator's renderer draws the
//! same shapes, shaded, over its scenes.

use crate::camera::CameraModel;
use crate::math::{Pose, Vec3};
use crate::raster::{CamVertex, Fill, Intrinsics, Mesh, Target, draw_triangles};
use crate::robot::{Geometry, Part, RobotModel, Shape};

/// A frame shows the robot (*self*) when at least this fraction of its
/// pixels is the robot's: 0.3 %, about 2,800 pixels at 720p, a gripper at
/// arm's length. The simulator's ground truth and the automatic labels
/// both use it.
pub const DEFAULT_SELF_VISIBLE_FRACTION: f64 = 0.003;

/// One of the robot's shapes with its mesh, on its link.
pub struct RobotShape {
    link: usize,
    shape: Shape,
    mesh: Mesh,
}

/// How [`draw_robot`] shades: an ambient term and one key light.
pub struct Lighting {
    /// Ambient light.
    pub ambient: f64,
    /// Strength of the key light.
    pub key_intensity: f64,
    /// Towards the key light, camera frame.
    pub key: Vec3,
}

/// Every shape of `robot` as a mesh, cylinders with `segments` sides.
#[must_use]
pub fn robot_shapes(robot: &RobotModel, segments: usize) -> Vec<RobotShape> {
    robot
        .links()
        .iter()
        .enumerate()
        .flat_map(|(link, l)| {
            l.shapes.iter().map(move |shape| RobotShape {
                link,
                shape: shape.clone(),
                mesh: match shape.geometry {
                    Geometry::Cylinder { radius, length } => {
                        Mesh::cylinder(radius, length, segments)
                    }
                    Geometry::Cuboid { size } => Mesh::cuboid(size),
                    Geometry::Sphere { radius } => Mesh::sphere(radius, segments, segments / 2),
                },
            })
        })
        .collect()
}

/// Draws every robot shape; with `lighting`, Gouraud-shaded in the robot's
/// colours, without, ids only.
pub fn draw_robot(
    target: &mut Target,
    intrinsics: &Intrinsics,
    shapes: &[RobotShape],
    camera_from_base: &Pose,
    link_poses: &[Pose],
    lighting: Option<&Lighting>,
) {
    let mut triangles: Vec<[CamVertex; 3]> = Vec::new();
    let mut shaded: Vec<CamVertex> = Vec::new();
    for rs in shapes {
        let camera_from_shape = *camera_from_base * link_poses[rs.link] * rs.shape.origin;
        let base = rs.shape.color.map(f64::from);
        shaded.clear();
        shaded.extend(
            rs.mesh
                .positions
                .iter()
                .zip(&rs.mesh.normals)
                .map(|(p, n)| {
                    let p = camera_from_shape.transform_point(*p);
                    let color = lighting.map_or([0.0; 3], |l| {
                        let n = camera_from_shape.transform_vector(*n);
                        let view = p.normalized();
                        let diffuse = l.key_intensity * n.dot(l.key).max(0.0);
                        let fill = 0.22 * n.dot(-view).max(0.0);
                        let half = (l.key - view).normalized();
                        let specular = 90.0 * n.dot(half).max(0.0).powi(24);
                        let light = l.ambient + diffuse + fill;
                        [0, 1, 2].map(|c| (base[c] * light + specular) as f32)
                    });
                    CamVertex {
                        p,
                        color,
                        uv: [0.0, 0.0],
                    }
                }),
        );
        triangles.clear();
        triangles.extend(
            rs.mesh
                .triangles
                .iter()
                .map(|t| t.map(|i| shaded[i as usize])),
        );
        draw_triangles(
            target,
            intrinsics,
            &triangles,
            &Fill::Shaded {
                id: rs.shape.part.id(),
            },
        );
    }
}

/// A small, fast render of the robot alone, for deciding which goals show
/// it: pixel counts per part at a low resolution.
pub struct RobotProbe {
    intrinsics: Intrinsics,
    shapes: Vec<RobotShape>,
    target: Target,
}

impl RobotProbe {
    /// Probe width in pixels (height follows the camera's aspect).
    pub const WIDTH: u32 = 160;

    /// A probe for `camera`'s field of view.
    #[must_use]
    pub fn new(robot: &RobotModel, camera: &CameraModel) -> Self {
        Self::with_width(robot, camera, Self::WIDTH)
    }

    /// A probe `width` pixels wide for `camera`'s field of view.
    #[must_use]
    pub fn with_width(robot: &RobotModel, camera: &CameraModel, width: u32) -> Self {
        let width = width.max(8);
        let height =
            (f64::from(width) * f64::from(camera.height) / f64::from(camera.width)).round() as u32;
        let small = camera.scaled(width, height.max(1));
        Self {
            intrinsics: Intrinsics {
                fx: small.fx,
                fy: small.fy,
                cx: small.cx,
                cy: small.cy,
            },
            shapes: robot_shapes(robot, 10),
            target: Target::new(width as usize, height.max(1) as usize),
        }
    }

    /// Visible pixels per part (indexed like [`Part::ALL`]) and the probe's pixel count.
    pub fn visible(&mut self, camera_from_base: &Pose, link_poses: &[Pose]) -> ([u32; 4], u32) {
        self.parts(camera_from_base, link_poses);
        let mut counts = [0u32; 4];
        for &id in &self.target.ids {
            if (1..=4).contains(&id) {
                counts[usize::from(id) - 1] += 1;
            }
        }
        (counts, self.target.ids.len() as u32)
    }

    /// The probe's rows and columns.
    #[must_use]
    pub fn size(&self) -> (usize, usize) {
        (self.target.width, self.target.height)
    }

    /// Renders the robot and returns each probe pixel's part id, row-major
    /// (0: not the robot; see [`part_of_id`]).
    pub fn parts(&mut self, camera_from_base: &Pose, link_poses: &[Pose]) -> &[u8] {
        self.target.inv_depth.fill(0.0);
        self.target.ids.fill(0);
        draw_robot(
            &mut self.target,
            &self.intrinsics,
            &self.shapes,
            camera_from_base,
            link_poses,
            None,
        );
        &self.target.ids
    }
}

/// Visible fraction of each part, given pixel counts and the image size.
#[must_use]
pub fn visible_fractions(visible_pixels: [u32; 4], width: u32, height: u32) -> [f64; 4] {
    let total = f64::from(width) * f64::from(height);
    visible_pixels.map(|p| f64::from(p) / total)
}

/// The part whose pixel id is `id`.
#[must_use]
pub fn part_of_id(id: u8) -> Option<Part> {
    Part::ALL.into_iter().find(|p| p.id() == id)
}
