//! The files a run leaves for people to read: an evaluation's report and
//! confusion matrices, saliency maps and overlays, and the mutual
//! information table between models, with the PNGs beside them.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use selfsense_labeler::dataset::DatasetReader;

use crate::checkpoint::Model;
use crate::error::{Error, Result};
use crate::eval::EvalReport;
use crate::mi::{MiReport, NullOptions};
use crate::plot;
use crate::predict::Input;
use crate::saliency::{Method, saliency_given};

/// Writes a report's JSON, Markdown and figures into `dir`: `eval.json`,
/// `eval.md`, `confusion.png` (every item) and `confusion-CASE.png` (each
/// confounding case), each matrix titled with the group, its unseen scene,
/// the split, the items it counts and their accuracy.
///
/// # Errors
/// A file cannot be written.
pub fn write_report(report: &EvalReport, dir: &Path) -> Result<()> {
    create_dir(dir)?;
    write(&dir.join("eval.json"), &to_json(report)?)?;
    write(&dir.join("eval.md"), report.markdown().as_bytes())?;
    // The split by its name in eval.json.
    let split = serde_json::to_value(report.split)
        .ok()
        .and_then(|v| v.as_str().map(str::to_owned))
        .unwrap_or_default();
    let title = |which: &str, c: &crate::eval::Confusion| {
        let mut t = format!(
            "group {} (unseen {}), {split}, {which}",
            report.group, report.test_scene
        );
        let _ = write!(t, ": accuracy {:.1} %", 100.0 * c.accuracy());
        t
    };
    crate::plot::confusion_titled(
        &report.overall,
        &title("all items", &report.overall),
        &dir.join("confusion.png"),
    )?;
    for (case, c) in &report.cases {
        crate::plot::confusion_titled(
            c,
            &title(&case.replace("case", "case "), c),
            &dir.join(format!("confusion-{case}.png")),
        )?;
    }
    Ok(())
}

/// How [`write_saliency_figures`] explains its items.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SaliencyFigures<'a> {
    /// Which gradients: each gives every item a map, an overlay and two
    /// tiles of its panel.
    pub methods: &'a [Method],
    /// Which class's logit.
    pub target: crate::saliency::Target,
    /// Opacity of the map drawn over the frame (FlashTorch's is 0.5).
    pub opacity: f32,
}

/// One explained item: what it is, what the network made of it, and its
/// figures (file names in the directory [`write_saliency_figures`] wrote).
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SaliencyEntry {
    /// Dataset item.
    pub item: usize,
    /// Its confounding case, 1 to 5.
    pub case: u8,
    /// Its label.
    pub label: selfsense_labeler::label::Tag,
    /// The network's probability of self.
    pub p_self: f32,
    /// Whether the network says self.
    pub predicted_self: bool,
    /// Whether the maps explain the self logit (else the environment one).
    pub explained_self: bool,
    /// "item 12: case 4 (…), label environment, predicted self (p(self)
    /// 0.91), gradients of the self logit".
    pub caption: String,
    /// `ITEM-panel.png`: the frame, then each method's map and overlay,
    /// titled, with the caption under them.
    pub panel: PathBuf,
    /// Each method's `ITEM-METHOD.png` (the map) and
    /// `ITEM-METHOD-overlay.png` (the map over the frame).
    pub files: Vec<PathBuf>,
}

impl SaliencyEntry {
    /// An environment item the network calls self.
    #[must_use]
    pub fn false_positive(&self) -> bool {
        self.predicted_self && self.label == selfsense_labeler::label::Tag::Environment
    }
}

/// Saliency figures of `items` into `dir`, as the paper shows them
/// (FlashTorch's maps, [`crate::saliency`]): per item `ITEM-panel.png` and
/// each method's `ITEM-METHOD.png` (the map, [`plot::colour`]'s dark blue
/// 0 to dark red 1, the map's mean at 0.5) and `ITEM-METHOD-overlay.png`
/// (the map over the frame); `saliency.md`, every panel with its caption
/// ([`saliency_markdown`]), and `saliency.json`, the entries. Returns the
/// entries, in the order of `items`.
///
/// # Errors
/// An item is not in the dataset, [`crate::saliency::Target::True`] is
/// asked of an item without a label, the dataset cannot be read, or a file
/// cannot be written.
pub fn write_saliency_figures(
    model: &Model,
    reader: &DatasetReader,
    items: &[usize],
    figures: &SaliencyFigures<'_>,
    dir: &Path,
) -> Result<Vec<SaliencyEntry>> {
    create_dir(dir)?;
    let size = reader.manifest().size;
    let mut entries = Vec::new();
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
        let large = magnified(&frame, 448);
        let label_self = item.tag == selfsense_labeler::label::Tag::SelfInView;
        let p_self = crate::predict::p_self(model, input);
        let explained_self = figures.target.explains_self(p_self, Some(label_self))?;
        let small = magnified(&frame, 224);
        let mut tiles = vec![("frame".to_owned(), small.clone())];
        let mut files = Vec::new();
        for &method in figures.methods {
            let s = saliency_given(
                model,
                input,
                method,
                figures.target,
                Some(label_self),
                p_self,
            )?;
            let (name, title) = match method {
                Method::Vanilla => ("vanilla", "vanilla gradient"),
                Method::Guided => ("guided", "guided backpropagation"),
            };
            let map = colour_mapped(&s.display_map(), s.size);
            let map_name = PathBuf::from(format!("{i}-{name}.png"));
            save_png(&map, &dir.join(&map_name))?;
            let overlay = over(&large, &map, figures.opacity);
            let overlay_name = PathBuf::from(format!("{i}-{name}-overlay.png"));
            save_png(&overlay, &dir.join(&overlay_name))?;
            tiles.push((title.to_owned(), magnified(&map, 224)));
            tiles.push((
                format!("{title}, over the frame"),
                over(&small, &map, figures.opacity),
            ));
            files.extend([map_name, overlay_name]);
        }
        let class = |is_self: bool| if is_self { "self" } else { "environment" };
        let caption = format!(
            "item {i}: case {} ({}), label {}, predicted {} (p(self) {p_self:.2}), gradients of the {} logit",
            item.case,
            crate::eval::case_description(&format!("case{}", item.case)),
            item.tag.as_str(),
            class(p_self >= 0.5),
            class(explained_self),
        );
        let panel = PathBuf::from(format!("{i}-panel.png"));
        let tiles: Vec<(&str, &image::RgbImage)> =
            tiles.iter().map(|(t, img)| (t.as_str(), img)).collect();
        plot::captioned_panel(&tiles, &caption, &dir.join(&panel))?;
        entries.push(SaliencyEntry {
            item: i,
            case: item.case,
            label: item.tag,
            p_self,
            predicted_self: p_self >= 0.5,
            explained_self,
            caption,
            panel,
            files,
        });
    }
    write(
        &dir.join("saliency.md"),
        saliency_markdown(&entries, Path::new("")).as_bytes(),
    )?;
    write(&dir.join("saliency.json"), &to_json(&entries)?)?;
    Ok(entries)
}

/// Every entry's panel as a Markdown figure with its caption under it (the
/// false positives marked), the panels at `prefix` (the figures' directory
/// relative to where the Markdown goes; empty beside them).
#[must_use]
pub fn saliency_markdown(entries: &[SaliencyEntry], prefix: &Path) -> String {
    let mut md = String::from(
        "Saliency as the paper's figures (FlashTorch): the gradient of one logit to the image, per pixel its largest signed value over the colour planes, standardised (the map's mean at 0.5, one standard deviation 0.1 away) and clipped to 0–1; dark blue 0 to dark red 1.\n",
    );
    for e in entries {
        let flag = if e.false_positive() {
            " (false positive)"
        } else {
            ""
        };
        let _ = write!(
            md,
            "\n![item {}]({})\n\n*{}*{flag}\n",
            e.item,
            prefix.join(&e.panel).display(),
            e.caption
        );
    }
    md
}

/// `img` enlarged by the whole factor that brings its width nearest `side`
/// from below (at least 1), pixels kept sharp.
fn magnified(img: &image::RgbImage, side: u32) -> image::RgbImage {
    let factor = (side / img.width().max(1)).max(1);
    image::imageops::resize(
        img,
        img.width() * factor,
        img.height() * factor,
        image::imageops::FilterType::Nearest,
    )
}

/// A map (`size × size`, 0–1) through [`plot::colour`].
fn colour_mapped(map: &[f32], size: u32) -> image::RgbImage {
    let mut img = image::RgbImage::new(size, size);
    for (k, v) in map.iter().enumerate() {
        img.put_pixel(
            k as u32 % size,
            k as u32 / size,
            image::Rgb(plot::colour(*v)),
        );
    }
    img
}

/// `map` stretched over `frame` at a uniform `opacity`, as FlashTorch
/// overlays it.
fn over(frame: &image::RgbImage, map: &image::RgbImage, opacity: f32) -> image::RgbImage {
    let alpha = (opacity.clamp(0.0, 1.0) * 255.0).round() as u8;
    let rgba = image::RgbaImage::from_fn(map.width(), map.height(), |x, y| {
        let [r, g, b] = map.get_pixel(x, y).0;
        image::Rgba([r, g, b, alpha])
    });
    plot::blend(frame, &rgba)
}

fn save_png(img: &image::RgbImage, path: &Path) -> Result<()> {
    img.save(path)
        .map_err(|e| Error::io("writing a figure", path, std::io::Error::other(e)))
}

/// The table of mutual information between every pair of `models`
/// (labelled `names`), with both nulls drawn [`NullOptions::default`] ways
/// and the files [`write_mi`] writes into `dir`; returns the Markdown and
/// the table.
///
/// # Errors
/// As [`write_mi`].
pub fn mi_table(models: &[Model], names: &[String], dir: &Path) -> Result<(String, Vec<Vec<f64>>)> {
    let report = write_mi(models, names, NullOptions::default(), dir)?;
    Ok((report.markdown(), report.table))
}

/// Mutual information between the final-layer weights of every pair of
/// `models` (labelled `names`) and its two nulls ([`crate::mi::mi_report`]),
/// written into `dir`: `mi.md` (the table, then "trained pairs: …; null
/// (independent init): m ± s; null (permuted): m ± s"), `mi.json` (the
/// [`MiReport`]) and `hist-A-B.png` for every ordered pair `A ≠ B` (1-based,
/// `A`'s weights along x), titled with the pair's mutual information.
///
/// # Errors
/// No models, names and models differ in number, the final layers differ in
/// size, or a file cannot be written.
pub fn write_mi(
    models: &[Model],
    names: &[String],
    null: NullOptions,
    dir: &Path,
) -> Result<MiReport> {
    let report = crate::mi::mi_report(models, names, null)?;
    create_dir(dir)?;
    let weights: Vec<Vec<f32>> = models
        .iter()
        .map(crate::mi::final_layer_weights)
        .collect::<Result<_, _>>()?;
    for (a, wa) in weights.iter().enumerate() {
        for (b, wb) in weights.iter().enumerate().filter(|(b, _)| *b != a) {
            let joint = crate::mi::joint(wa, wb, crate::mi::BINS)?;
            let (x_label, y_label) = (
                format!("{} fc2 weight", names[a]),
                format!("{} fc2 weight", names[b]),
            );
            let title = format!("{} vs {}: MI = {:.3} nats", names[a], names[b], joint.mi);
            plot::joint_histogram(
                &plot::JointHistogram {
                    counts: &joint.counts,
                    bins: joint.bins,
                    x_range: joint.a_range,
                    y_range: joint.b_range,
                    x_label: &x_label,
                    y_label: &y_label,
                    title: &title,
                },
                &dir.join(format!("hist-{}-{}.png", a + 1, b + 1)),
            )?;
        }
    }
    write(&dir.join("mi.md"), report.markdown().as_bytes())?;
    write(&dir.join("mi.json"), &to_json(&report)?)?;
    Ok(report)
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
