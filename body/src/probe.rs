//! The robot alone, rendered small and fast: which pixels each part covers
//! for a camera and a set of link poses. The automatic labeller and the
//! simulator's goal sampler count them; the simulator's renderer draws the
//! same shapes, shaded, over its scenes.

use crate::camera::CameraModel;
use crate::math::{Pose, Vec3};
use crate::raster::{CamVertex, Fill, Intrinsics, Mesh, Target, draw_triangles};
use crate::robot::{Geometry, Part, RobotModel};

/// A frame shows the robot (*self*) when at least this fraction of its
/// pixels is the robot's: 0.3 %, about 2,800 pixels at 720p, a gripper at
/// arm's length. The simulator's ground truth and the automatic labels
/// both use it.
pub const DEFAULT_SELF_VISIBLE_FRACTION: f64 = 0.003;

/// Pixel id of the robot's surfaces that belong to no [`Part`] (the torso
/// and head in the mesh look): drawn, and counted as no part.
pub const UNCOUNTED_ID: u8 = 5;

/// One of the robot's shapes with its mesh, on its link.
pub struct RobotShape {
    pub(crate) link: usize,
    /// `link_from_shape`.
    pub(crate) origin: Pose,
    /// sRGB colour.
    pub(crate) color: [u8; 3],
    /// Pixel id: its part's, or [`UNCOUNTED_ID`].
    pub(crate) id: u8,
    pub(crate) mesh: Mesh,
    /// A sphere holding every vertex, shape frame: centre and radius.
    bound: (Vec3, f64),
}

impl RobotShape {
    pub(crate) fn new(link: usize, origin: Pose, color: [u8; 3], id: u8, mesh: Mesh) -> Self {
        let n = mesh.positions.len().max(1) as f64;
        let centre = mesh
            .positions
            .iter()
            .fold(Vec3::new(0.0, 0.0, 0.0), |s, p| s + *p)
            * (1.0 / n);
        let radius = mesh
            .positions
            .iter()
            .map(|p| (*p - centre).length())
            .fold(0.0, f64::max);
        Self {
            link,
            origin,
            color,
            id,
            mesh,
            bound: (centre, radius),
        }
    }

    /// Whether no part of the shape can be in `target`'s view, for the
    /// shape's pose in the camera frame: its bounding sphere lies wholly
    /// behind the near plane or outside one of the frustum's sides.
    fn out_of_view(&self, camera_from_shape: &Pose, k: &Intrinsics, target: &Target) -> bool {
        let c = camera_from_shape.transform_point(self.bound.0);
        let r = self.bound.1;
        if c.z + r < crate::raster::NEAR_M {
            return true;
        }
        // Each side plane through the optical centre, as (a, b) with
        // a·x + b·z >= 0 inside for x (or y) along the image's axis.
        let (w, h) = (target.width as f64, target.height as f64);
        let sides = [
            (c.x, -(-k.cx / k.fx)),
            (-c.x, (w - k.cx) / k.fx),
            (c.y, -(-k.cy / k.fy)),
            (-c.y, (h - k.cy) / k.fy),
        ];
        sides.iter().any(|&(along, slope)| {
            // along + slope·z >= 0 inside; distance scaled by the normal's length.
            (along + slope * c.z) / (1.0 + slope * slope).sqrt() < -r
        })
    }

    /// The index of the link it is on.
    #[must_use]
    pub fn link(&self) -> usize {
        self.link
    }

    /// The pixel id it is drawn with: its part's ([`Part::id`]), or
    /// [`UNCOUNTED_ID`].
    #[must_use]
    pub fn id(&self) -> u8 {
        self.id
    }

    /// Its triangles.
    #[must_use]
    pub fn triangle_count(&self) -> usize {
        self.mesh.triangles.len()
    }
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
    robot_shapes_grown(robot, segments, [0.0; 4])
}

/// Every shape of `robot` as a mesh, cylinders with `segments` sides, each
/// grown on every side by its part's margin in `margins_m` (metres,
/// indexed like [`Part::ALL`]; negative or non-finite margins count as 0):
/// a cylinder's radius by the margin and its length by twice it, a box's
/// edges by twice it, a sphere's radius by it. With margins of 0 these are
/// [`robot_shapes`].
#[must_use]
pub fn robot_shapes_grown(
    robot: &RobotModel,
    segments: usize,
    margins_m: [f64; 4],
) -> Vec<RobotShape> {
    let margins_m = margins_m.map(|m| if m.is_finite() { m.max(0.0) } else { 0.0 });
    robot
        .links()
        .iter()
        .enumerate()
        .flat_map(|(link, l)| {
            l.shapes.iter().map(move |shape| {
                let m = margins_m[usize::from(shape.part.id()) - 1];
                let mesh = match shape.geometry {
                    Geometry::Cylinder { radius, length } => {
                        Mesh::cylinder(radius + m, length + 2.0 * m, segments)
                    }
                    Geometry::Cuboid { size } => Mesh::cuboid(size.map(|e| e + 2.0 * m)),
                    Geometry::Sphere { radius } => Mesh::sphere(radius + m, segments, segments / 2),
                };
                RobotShape::new(link, shape.origin, shape.color, shape.part.id(), mesh)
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
        let camera_from_shape = *camera_from_base * link_poses[rs.link] * rs.origin;
        if rs.out_of_view(&camera_from_shape, intrinsics, target) {
            continue;
        }
        let base = rs.color.map(f64::from);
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
        draw_triangles(target, intrinsics, &triangles, &Fill::Shaded { id: rs.id });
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

    /// Sides of the polygons the probe draws cylinders with.
    pub const SEGMENTS: usize = 10;

    /// A probe for `camera`'s field of view.
    #[must_use]
    pub fn new(robot: &RobotModel, camera: &CameraModel) -> Self {
        Self::with_width(robot, camera, Self::WIDTH)
    }

    /// A probe `width` pixels wide for `camera`'s field of view.
    #[must_use]
    pub fn with_width(robot: &RobotModel, camera: &CameraModel, width: u32) -> Self {
        Self::with_margins(robot, camera, width, [0.0; 4])
    }

    /// A probe `width` pixels wide for `camera`'s field of view that draws
    /// every shape grown on every side by its part's margin in `margins_m`
    /// (metres, indexed like [`Part::ALL`]; see [`robot_shapes_grown`]);
    /// with margins of 0 it is [`RobotProbe::with_width`]'s.
    #[must_use]
    pub fn with_margins(
        robot: &RobotModel,
        camera: &CameraModel,
        width: u32,
        margins_m: [f64; 4],
    ) -> Self {
        Self::with_shapes(
            camera,
            width,
            robot_shapes_grown(robot, Self::SEGMENTS, margins_m),
        )
    }

    /// A probe `width` pixels wide for `camera`'s field of view that draws
    /// `shapes` (e.g. [`crate::meshes::look_shapes`]'s: the robot as the
    /// simulator draws it) instead of the collision model.
    #[must_use]
    pub fn with_shapes(camera: &CameraModel, width: u32, shapes: Vec<RobotShape>) -> Self {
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
            shapes,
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Setup;
    use crate::camera::Eye;

    /// The robot's pixels per part, seen from its own camera in the first
    /// seeded random pose that shows every part, through `probe` made for it.
    fn counts(probe: impl Fn(&RobotModel, &CameraModel) -> RobotProbe) -> [u32; 4] {
        let setup = Setup::built_in().unwrap();
        let robot = &setup.robot;
        let head = robot.joint("head_pan").unwrap();
        let mut bare = RobotProbe::new(robot, &setup.camera);
        let mut rng = crate::rng::Rng::new(5, 0x3a4);
        for _ in 0..5000 {
            let mut q = robot.zero_positions();
            for (j, joint) in robot.joints().iter().enumerate() {
                if j != head && joint.lower < joint.upper {
                    q[j] = rng.range(joint.lower, joint.upper);
                }
            }
            let poses = robot.forward(&q);
            let camera_from_base = setup
                .camera
                .base_from_eye(robot, &poses, Eye::Left)
                .unwrap()
                .inverse();
            if bare
                .visible(&camera_from_base, &poses)
                .0
                .iter()
                .all(|&n| n > 40)
            {
                return probe(robot, &setup.camera)
                    .visible(&camera_from_base, &poses)
                    .0;
            }
        }
        panic!("no pose in 5000 shows every part");
    }

    fn grown(margins_m: [f64; 4]) -> [u32; 4] {
        counts(|robot, camera| RobotProbe::with_margins(robot, camera, 160, margins_m))
    }

    #[test]
    fn a_margin_grows_only_its_parts_and_zero_or_nonsense_is_none() {
        let bare = counts(RobotProbe::new);
        assert!(bare.iter().all(|&n| n > 0), "{bare:?}");
        assert_eq!(grown([0.0; 4]), bare);
        assert_eq!(grown([-0.05, f64::NAN, -1.0, f64::INFINITY]), bare);
        let arms = grown([0.03, 0.0, 0.03, 0.0]);
        assert!(arms[0] > bare[0] && arms[2] > bare[2], "{arms:?} {bare:?}");
        // Grown arms can only hide more of the grippers, never show more.
        assert!(
            arms[1] <= bare[1] && arms[3] <= bare[3],
            "{arms:?} {bare:?}"
        );
        let all = grown([0.03; 4]);
        assert!(all[1] > arms[1] && all[3] > arms[3], "{all:?} {arms:?}");
    }
}
