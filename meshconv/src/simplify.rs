//! Welding, simplification (meshoptimizer, through `meshopt`) and normals.

use std::collections::{BTreeMap, BTreeSet};

use meshopt::SimplifyOptions;

/// Vertices with normals, and triangles over them.
pub struct Shaded {
    /// Positions, m.
    pub positions: Vec<[f64; 3]>,
    /// Unit normals, one per position.
    pub normals: Vec<[f64; 3]>,
    /// Triangles, counter-clockwise seen from outside.
    pub triangles: Vec<[u32; 3]>,
}

/// Triangles over positions, counter-clockwise seen from outside.
#[derive(Debug, Clone, Default)]
pub struct TriMesh {
    /// Positions, m.
    pub positions: Vec<[f64; 3]>,
    /// Triangles.
    pub triangles: Vec<[u32; 3]>,
}

impl TriMesh {
    /// Only the positions the triangles use, coincident positions merged,
    /// degenerate triangles (two corners on one position) left out; the
    /// order of first use is kept, so the result follows from the input.
    pub fn welded(&self) -> Self {
        let mut index: BTreeMap<[u64; 3], u32> = BTreeMap::new();
        let mut out = Self::default();
        let mut remap = vec![u32::MAX; self.positions.len()];
        for t in &self.triangles {
            let mut corners = [0u32; 3];
            for (k, &i) in t.iter().enumerate() {
                let i = i as usize;
                if remap[i] == u32::MAX {
                    let p = self.positions[i];
                    let key = p.map(f64::to_bits);
                    remap[i] = *index.entry(key).or_insert_with(|| {
                        out.positions.push(p);
                        (out.positions.len() - 1) as u32
                    });
                }
                corners[k] = remap[i];
            }
            if corners[0] != corners[1] && corners[1] != corners[2] && corners[0] != corners[2] {
                out.triangles.push(corners);
            }
        }
        out
    }

    /// meshoptimizer's edge-collapse simplification, to as few triangles as
    /// keep every surface within `error_m` metres of the original, with the
    /// vertices in `seams` (where the mesh meets another material's piece)
    /// locked so neighbouring pieces stay joined.
    pub fn simplified(&self, error_m: f64, seams: &BTreeSet<[u64; 3]>) -> Self {
        let positions: Vec<[f32; 3]> = self.positions.iter().map(|p| p.map(|v| v as f32)).collect();
        let locks: Vec<bool> = self
            .positions
            .iter()
            .map(|p| seams.contains(&p.map(f64::to_bits)))
            .collect();
        let indices: Vec<u32> = self.triangles.iter().flatten().copied().collect();
        let mut result_error = 0.0f32;
        let kept = meshopt::simplify_with_locks_decoder(
            &indices,
            &positions,
            &locks,
            0,
            error_m as f32,
            SimplifyOptions::ErrorAbsolute,
            Some(&mut result_error),
        );
        Self {
            positions: self.positions.clone(),
            triangles: kept.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect(),
        }
        .welded()
    }

    /// Vertices with normals: the faces around each position are grouped,
    /// in face order, with the first group whose first face turns less than
    /// `crease_deg` from theirs; each group is one vertex whose normal is
    /// its faces' area-weighted mean (hard edges stay hard, curved shells
    /// smooth).
    pub fn shaded(&self, crease_deg: f64) -> Shaded {
        let face_normals: Vec<[f64; 3]> = self
            .triangles
            .iter()
            .map(|t| {
                let [a, b, c] = t.map(|i| self.positions[i as usize]);
                cross(sub(b, a), sub(c, a))
            })
            .collect();
        let unit = |v: [f64; 3]| {
            let n = dot(v, v).sqrt();
            if n > 0.0 {
                v.map(|c| c / n)
            } else {
                [0.0, 0.0, 1.0]
            }
        };
        let mut around: Vec<Vec<(usize, usize)>> = vec![Vec::new(); self.positions.len()];
        for (f, t) in self.triangles.iter().enumerate() {
            for (k, &i) in t.iter().enumerate() {
                around[i as usize].push((f, k));
            }
        }
        let cos_crease = crease_deg.to_radians().cos();
        let mut positions = Vec::new();
        let mut normals = Vec::new();
        let mut triangles = vec![[0u32; 3]; self.triangles.len()];
        for (i, corners) in around.iter().enumerate() {
            // (first face's unit normal, sum of area-weighted normals, vertex)
            let mut groups: Vec<([f64; 3], [f64; 3], u32)> = Vec::new();
            for &(f, k) in corners {
                let own = unit(face_normals[f]);
                let g = if let Some(g) = groups.iter().position(|g| dot(g.0, own) >= cos_crease) {
                    g
                } else {
                    positions.push(self.positions[i]);
                    normals.push([0.0; 3]);
                    groups.push((own, [0.0; 3], (positions.len() - 1) as u32));
                    groups.len() - 1
                };
                groups[g].1 = add(groups[g].1, face_normals[f]);
                triangles[f][k] = groups[g].2;
            }
            for (_, sum, v) in groups {
                normals[v as usize] = unit(sum);
            }
        }
        Shaded {
            positions,
            normals,
            triangles,
        }
    }
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn add(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] + b[0], a[1] + b[1], a[2] + b[2]]
}

fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
