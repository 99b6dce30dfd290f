//! The files a run leaves for people to read: an evaluation's report and
//! confusion matrices, saliency maps and overlays, and the mutual
//! information table between models, with the PNGs beside them.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use selfsense_labeler::dataset::DatasetReader;

use crate::checkpoint::Model;
use crate::error::{Error, Result};
use crate::eval::EvalReport;
use crate::mi::{BINS, final_layer_weights, mutual_information};
use crate::plot;
use crate::predict::Input;
use crate::saliency::{Method, saliency};

/// Writes a report's JSON, Markdown and figures into `dir`.
pub fn write_report(report: &EvalReport, dir: &Path) -> Result<()> {
    create_dir(dir)?;
    write(&dir.join("eval.json"), &to_json(report)?)?;
    write(&dir.join("eval.md"), report.markdown().as_bytes())?;
    crate::plot::confusion(&report.overall, &dir.join("confusion.png"))?;
    for (case, c) in &report.cases {
        crate::plot::confusion(c, &dir.join(format!("confusion-{case}.png")))?;
    }
    Ok(())
}

/// Writes saliency figures of `items` into `dir`; returns the files written.
pub fn write_saliency(
    model: &Model,
    reader: &DatasetReader,
    items: &[usize],
    methods: &[Method],
    opacity: f32,
    dir: &Path,
) -> Result<Vec<PathBuf>> {
    create_dir(dir)?;
    let size = reader.manifest().size;
    let mut written = Vec::new();
    for &i in items {
        let item = reader
            .manifest()
            .items
            .get(i)
            .ok_or_else(|| Error::InvalidArgument(format!("item {i} is not in the dataset")))?
            .clone();
        let mut pixels = vec![0u8; reader.image_bytes()];
        reader.read_image(item.image, &mut pixels)?;
        let proprio = reader.proprio(item.proprio).to_vec();
        let mask = if model.info.train.proprio_mask {
            let mut mask = vec![0u8; reader.image_bytes() / 3];
            reader.read_mask(item.proprio, &mut mask)?;
            Some(mask)
        } else {
            None
        };
        let input = Input {
            pixels: &pixels,
            proprio: &proprio,
            mask: mask.as_deref(),
        };
        let frame =
            image::RgbImage::from_raw(size, size, input.pixels.to_vec()).ok_or_else(|| {
                Error::InvalidArgument(
                    "the dataset's image size does not match its bytes".to_owned(),
                )
            })?;
        let scale = (448 / size).max(1);
        let frame = image::imageops::resize(
            &frame,
            size * scale,
            size * scale,
            image::imageops::FilterType::Nearest,
        );
        for &method in methods {
            let s = saliency(model, input, method);
            let name = match method {
                Method::Vanilla => "vanilla",
                Method::Guided => "guided",
            };
            let map = plot::saliency_rgba(&s.map, s.size, 1.0);
            let map_path = dir.join(format!("{i}-{name}.png"));
            plot::save_rgba(&map, &map_path)?;
            let overlay = plot::blend(&frame, &plot::saliency_rgba(&s.map, s.size, opacity));
            let overlay_path = dir.join(format!("{i}-{name}-overlay.png"));
            overlay.save(&overlay_path).map_err(|e| {
                Error::io("writing a figure", &overlay_path, std::io::Error::other(e))
            })?;
            written.extend([map_path, overlay_path]);
        }
    }
    Ok(written)
}

/// `count` entries spread evenly over `v`.
#[must_use]
pub fn spread(v: &[usize], count: usize) -> Vec<usize> {
    if v.is_empty() || count == 0 {
        return Vec::new();
    }
    let count = count.min(v.len());
    (0..count).map(|k| v[k * v.len() / count]).collect()
}

/// The table of mutual information between every pair of `models`
/// (labelled `names`), with histograms written into `dir`; returns Markdown.
pub fn mi_table(models: &[Model], names: &[String], dir: &Path) -> Result<(String, Vec<Vec<f64>>)> {
    create_dir(dir)?;
    let weights: Vec<Vec<f32>> = models
        .iter()
        .map(final_layer_weights)
        .collect::<Result<_, _>>()?;
    let n = models.len();
    let mut table = vec![vec![0.0; n]; n];
    for a in 0..n {
        for b in 0..n {
            let (mi, hist) = mutual_information(&weights[a], &weights[b], BINS)?;
            table[a][b] = mi;
            if a < b {
                crate::plot::histogram(
                    &hist,
                    BINS,
                    &dir.join(format!("hist-{}-{}.png", a + 1, b + 1)),
                )?;
            }
        }
    }
    let mut md = String::from("| MI (nats) |");
    for name in names {
        let _ = write!(md, " {name} |");
    }
    md.push_str("\n|---|");
    md.push_str(&"---|".repeat(n));
    md.push('\n');
    for (a, row) in table.iter().enumerate() {
        let _ = write!(md, "| {} |", names[a]);
        for v in row {
            let _ = write!(md, " {v:.3} |");
        }
        md.push('\n');
    }
    write(&dir.join("mi.md"), md.as_bytes())?;
    write(&dir.join("mi.json"), &to_json(&table)?)?;
    Ok((md, table))
}

fn create_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| Error::io("creating the directory", dir, e))
}

fn write(path: &Path, bytes: &[u8]) -> Result<()> {
    std::fs::write(path, bytes).map_err(|e| Error::io("writing", path, e))
}

fn to_json(value: &impl serde::Serialize) -> Result<Vec<u8>> {
    serde_json::to_vec_pretty(value)
        .map_err(|e| Error::InvalidArgument(format!("a report does not serialise: {e}")))
}
