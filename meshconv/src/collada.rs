//! Triangles by material from a Collada file, through `dae-parser`'s
//! document model: the visual scene's nodes (their `<matrix>`,
//! `<translate>`, `<rotate>` and `<scale>`), each `<instance_geometry>`'s
//! `<mesh>` (`<polylist>` and `<triangles>` on the `VERTEX` input's
//! positions), its materials through `<instance_material>` → `<material>` →
//! effect → `<diffuse><color>`, and the document's `<unit meter>` and
//! `<up_axis>`. Every index is checked against its array.

use std::collections::BTreeMap;
use std::path::Path;

use anyhow::{Context, Result, bail};
use dae_parser::{
    ColorParam, Document, Effect, Geometry, Material, Node, Primitive, Semantic, Shader, Transform,
    UpAxis, Url,
};

use crate::affine::Affine;

/// One material's triangles, positions in the file's Z-up frame in metres.
pub struct Surface {
    /// The material's name (its `name`, else its id).
    pub material: String,
    /// Diffuse colour as the file gives it (linear, 0..1).
    pub diffuse: [f32; 3],
    /// Positions, m.
    pub positions: Vec<[f64; 3]>,
    /// Triangles, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

fn fragment(url: &Url) -> &str {
    match url {
        Url::Fragment(s) | Url::Other(s) => s.trim_start_matches('#'),
    }
}

/// Reads every surface of `path`'s visual scene.
pub fn read(path: &Path) -> Result<Vec<Surface>> {
    let doc = Document::from_file(path)
        .map_err(|e| anyhow::anyhow!("{e:?}"))
        .with_context(|| format!("reading Collada {}", path.display()))?;
    let meter = f64::from(doc.asset.unit.meter);
    if !(meter.is_finite() && meter > 0.0) {
        bail!(
            "{}: <unit meter> {meter} is not a positive number",
            path.display()
        );
    }
    // Into Z up, x forward as the file's own axes are named.
    let up = match doc.asset.up_axis {
        UpAxis::ZUp => Affine::IDENTITY,
        UpAxis::YUp => Affine::from_rows([
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, -1.0, 0.0],
            [0.0, 1.0, 0.0, 0.0],
        ]),
        UpAxis::XUp => Affine::from_rows([
            [0.0, -1.0, 0.0, 0.0],
            [1.0, 0.0, 0.0, 0.0],
            [0.0, 0.0, 1.0, 0.0],
        ]),
    };
    let root = up * Affine::scale([meter; 3]);
    let scene = doc
        .get_visual_scene()
        .with_context(|| format!("{}: no visual scene", path.display()))?;
    let mut by_material: BTreeMap<String, Surface> = BTreeMap::new();
    let ctx = Context_ { doc: &doc, path };
    for node in &scene.nodes {
        ctx.node(node, root, &mut by_material)?;
    }
    if by_material.is_empty() {
        bail!("{}: its visual scene instantiates no mesh", path.display());
    }
    Ok(by_material.into_values().collect())
}

struct Context_<'a> {
    doc: &'a Document,
    path: &'a Path,
}

impl Context_<'_> {
    fn node(&self, node: &Node, parent: Affine, out: &mut BTreeMap<String, Surface>) -> Result<()> {
        let mut frame = parent;
        for t in &node.transforms {
            frame = frame
                * transform(t)
                    .with_context(|| format!("{}: node {:?}", self.path.display(), node.id))?;
        }
        for instance in &node.instance_geometry {
            let geometries = self
                .doc
                .local_map::<Geometry>()
                .map_err(|e| anyhow::anyhow!("{e:?}"))?;
            let id = fragment(&instance.url);
            let geometry = geometries
                .get_str(id)
                .with_context(|| format!("{}: no geometry {id}", self.path.display()))?;
            let mut symbols: BTreeMap<&str, &str> = BTreeMap::new();
            if let Some(bind) = &instance.data.bind_material {
                for m in &bind.instance_material {
                    symbols.insert(m.symbol.as_str(), fragment(&m.target));
                }
            }
            self.geometry(geometry, frame, &symbols, out)?;
        }
        for child in &node.children {
            self.node(child, frame, out)?;
        }
        Ok(())
    }

    fn material(&self, id: &str) -> Result<(String, [f32; 3])> {
        let materials = self
            .doc
            .local_map::<Material>()
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        let effects = self
            .doc
            .local_map::<Effect>()
            .map_err(|e| anyhow::anyhow!("{e:?}"))?;
        let material = materials
            .get_str(id)
            .with_context(|| format!("{}: no material {id}", self.path.display()))?;
        let effect_id = fragment(&material.instance_effect.url);
        let effect = effects
            .get_str(effect_id)
            .with_context(|| format!("{}: no effect {effect_id}", self.path.display()))?;
        let diffuse = effect
            .get_common_profile()
            .and_then(|p| p.technique.data.shaders.first())
            .and_then(|s| match s {
                Shader::Blinn(s) => s.diffuse.as_deref(),
                Shader::Lambert(s) => s.diffuse.as_deref(),
                Shader::Phong(s) => s.diffuse.as_deref(),
                Shader::Constant(_) => None,
            })
            .and_then(|d| match d {
                ColorParam::Color(c) => Some([c[0], c[1], c[2]]),
                _ => None,
            })
            .with_context(|| {
                format!(
                    "{}: effect {effect_id} gives no diffuse colour",
                    self.path.display()
                )
            })?;
        let name = material
            .name
            .clone()
            .or_else(|| material.id.clone())
            .unwrap_or_else(|| id.to_owned());
        Ok((name, diffuse))
    }

    fn geometry(
        &self,
        geometry: &Geometry,
        frame: Affine,
        symbols: &BTreeMap<&str, &str>,
        out: &mut BTreeMap<String, Surface>,
    ) -> Result<()> {
        let path = self.path.display();
        let Some(mesh) = geometry.element.as_mesh() else {
            bail!("{path}: geometry {:?} is not a <mesh>", geometry.id);
        };
        let vertices = mesh
            .vertices
            .as_ref()
            .with_context(|| format!("{path}: a mesh has no <vertices>"))?;
        let position_input = vertices
            .inputs
            .iter()
            .find(|i| i.semantic == Semantic::Position)
            .with_context(|| format!("{path}: <vertices> has no POSITION"))?;
        let source_id = fragment(&position_input.source);
        let source = mesh
            .sources
            .iter()
            .find(|s| s.id.as_deref() == Some(source_id))
            .with_context(|| format!("{path}: no source {source_id}"))?;
        let Some(dae_parser::ArrayElement::Float(array)) = &source.array else {
            bail!("{path}: source {source_id} is not a float array");
        };
        let accessor = &source.accessor;
        if accessor.stride < 3 {
            bail!(
                "{path}: source {source_id}'s stride {} is under 3",
                accessor.stride
            );
        }
        let mut positions = Vec::with_capacity(accessor.count);
        for k in 0..accessor.count {
            let at = accessor.offset + k * accessor.stride;
            let p = array.val.get(at..at + 3).with_context(|| {
                format!("{path}: source {source_id} is shorter than its accessor")
            })?;
            positions.push(frame.point([f64::from(p[0]), f64::from(p[1]), f64::from(p[2])]));
        }
        let flip = frame.determinant() < 0.0;
        for primitive in &mesh.elements {
            let (inputs, material, polygons): (_, _, Vec<&[u32]>) = match primitive {
                Primitive::PolyList(p) => {
                    let stride = p.inputs.stride.max(1);
                    let mut polygons = Vec::with_capacity(p.data.vcount.len());
                    let mut at = 0usize;
                    for &n in &*p.data.vcount {
                        let len = n as usize * stride;
                        let slice = p.data.prim.get(at..at + len).with_context(|| {
                            format!("{path}: a <polylist>'s <p> is shorter than its <vcount>")
                        })?;
                        polygons.push(slice);
                        at += len;
                    }
                    (&p.inputs, &p.material, polygons)
                }
                Primitive::Triangles(t) => {
                    let stride = t.inputs.stride.max(1);
                    let prim = t.data.prim.as_deref().unwrap_or(&[]);
                    (&t.inputs, &t.material, prim.chunks(3 * stride).collect())
                }
                _ => bail!("{path}: only <polylist> and <triangles> are read"),
            };
            let stride = inputs.stride.max(1);
            let vertex_offset = inputs
                .inputs
                .iter()
                .find(|i| i.input.semantic == Semantic::Vertex)
                .with_context(|| format!("{path}: a primitive has no VERTEX input"))?
                .offset as usize;
            let symbol = material
                .as_deref()
                .with_context(|| format!("{path}: a primitive names no material"))?;
            let material_id = symbols.get(symbol).copied().unwrap_or(symbol);
            let (name, diffuse) = self.material(material_id)?;
            let surface = out.entry(name.clone()).or_insert_with(|| Surface {
                material: name,
                diffuse,
                positions: positions.clone(),
                triangles: Vec::new(),
            });
            if surface.positions.len() != positions.len() {
                bail!(
                    "{path}: material {} is used by two meshes",
                    surface.material
                );
            }
            for polygon in polygons {
                let corners: Vec<u32> = polygon
                    .chunks(stride)
                    .map(|c| c.get(vertex_offset).copied())
                    .collect::<Option<_>>()
                    .with_context(|| format!("{path}: a polygon's indices are cut short"))?;
                if let Some(bad) = corners.iter().find(|&&i| i as usize >= positions.len()) {
                    bail!(
                        "{path}: vertex index {bad} is past the {} positions",
                        positions.len()
                    );
                }
                // A fan over the polygon's corners.
                for k in 1..corners.len().saturating_sub(1) {
                    let t = [corners[0], corners[k], corners[k + 1]];
                    surface
                        .triangles
                        .push(if flip { [t[0], t[2], t[1]] } else { t });
                }
            }
        }
        Ok(())
    }
}

fn transform(t: &Transform) -> Result<Affine> {
    Ok(match t {
        Transform::Matrix(m) => {
            let m = m.0.map(f64::from);
            // Collada writes matrices row by row.
            Affine::from_rows([
                [m[0], m[1], m[2], m[3]],
                [m[4], m[5], m[6], m[7]],
                [m[8], m[9], m[10], m[11]],
            ])
        }
        Transform::Translate(v) => {
            let v = v.0.map(f64::from);
            Affine::from_rows([
                [1.0, 0.0, 0.0, v[0]],
                [0.0, 1.0, 0.0, v[1]],
                [0.0, 0.0, 1.0, v[2]],
            ])
        }
        Transform::Rotate(r) => {
            let r = r.0.map(f64::from);
            Affine::rotation([r[0], r[1], r[2]], r[3].to_radians())
        }
        Transform::Scale(s) => Affine::scale(s.0.map(f64::from)),
        Transform::LookAt(_) | Transform::Skew(_) => bail!("<lookat> and <skew> are not read"),
    })
}
