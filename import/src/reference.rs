//! The paper authors' own data layout (cvas-ug/towards-sa) turned into
//! labelled sessions.
//!
//! # The layout
//!
//! Read from the authors' repository: the capture node
//! `ros/myfirstpkg/src/generateds_real.py`, the organiser
//! `dataorganizer_csv.py`, the loader `dataloading.py`, the clean-up
//! `generalscripts/moveunwantedfiles.py`, the scripts that rewrite joint
//! files (`generalscripts/randomvelocity.py`,
//! `datasetscripts/GenerateFile_of_BaxterProInfoWitheEnvPronames.py`) and
//! the index files `20190925unseen/20190925fc/20190925fc.csv`,
//! `20190925unseen/20190925fc/20190925fc_case3.csv`,
//! `20190925fcfgft/train.csv`.
//!
//! * **One dataset folder** (theirs is `20190925/`) holds four folders per
//!   *scene* and *class*: `images_right_<scene><class>/`,
//!   `images_left_<scene><class>/`, `images_disparity_<scene><class>/` and
//!   `pro_<scene><class>/`. The scene is a short code — `fc` front
//!   computers, `ft` front towel, `il` in lab, `fg` front glass (the
//!   paper's Table I) — and the class is `me` (the arms in view: *self*) or
//!   `env` (the arms out of view: *environment*). The class is the sample's
//!   label: the loader's target is `"env" in` the left image's path.
//! * **One sample** is four files sharing a capture counter `N` and the
//!   Unix seconds `S` of the stamp, the date `D` being the capture day:
//!   `images_right_…/D_imagerightN_S.jpg` and `images_left_…/D_imageleftN_S.jpg`
//!   (the ZED's right and left raw colour images, JPEG from `OpenCV`'s
//!   `imwrite` of `bgr8`), `pro_…/D_proN_S.yaml` (the paired
//!   `/robot/joint_states` message) and `images_disparity_…/D_disparityN_S.yaml`
//!   (the disparity image). The other names follow from the right image's
//!   by replacing `imageright` (the organiser's rule); samples whose files
//!   did not match were moved out of the folders by `moveunwantedfiles.py`.
//!   The capture node saved a sample when `MoveIt` reported a goal reached,
//!   pairing image and joints with an approximate-time filter (0.1 s).
//! * **The joint-state file** is the `sensor_msgs/JointState` message as
//!   `PyYAML`'s full dumper writes a ROS 1 (genpy) message:
//!   `!!python/object/new:sensor_msgs.msg._JointState.JointState` whose
//!   `state` lists the slots in order — header (itself `state: [seq,
//!   stamp, frame_id]`, the stamp `state: [secs, nsecs]`), names, then
//!   positions, velocities and efforts as `!!python/tuple` — in flow or
//!   block style. Files rewritten by the authors' later scripts are plain
//!   mappings (`header`, `name`, `position`, `velocity`, `effort`), which
//!   is also what `str()` of the message gives; both are read.
//! * **The CSV index files** have the header `right,left,disparity,proprioception`
//!   and one row per sample with absolute paths on the authors' machine
//!   (`/home/ali/Pytorchwork/20190925/images_right_fcme/…`). The organiser
//!   writes one per class and experimental group (`20190925_me_fcilfg.csv`),
//!   the 80/20 split of a group (`train.csv`, `eval.csv`) and one per
//!   unseen scene (`20190925fc.csv`: its `me` rows, then its `env` rows);
//!   its confounding cases (`…_case3.csv`, `…_case4.csv`, `…_caseall.csv`)
//!   pair one sample's image with another's joint states, so their rows are
//!   not recorded samples. The network reads the right image (column 0).
//!
//! # What an import writes
//!
//! One session per scene and class folder group, named `<scene>_<class>.mcap`
//! (`front_computers_self.mcap`; an unknown scene code is used as it
//! is), its description's scene the paper's scene name and its class `self`
//! for `me` and `environment` for `env`. Each sample becomes its
//! `/robot/joint_states` message and its image on
//! `/zed/zed_node/right_raw/image_raw_color` (the capture node's topic;
//! `…/compressed` holding the JPEG file's bytes unchanged, or decoded to
//! `rgb8`), the other eye's image on its topic likewise, and a
//! `/selfsense/samples` pairing, written by the recorder exactly as
//! `selfsense record` writes. The layout keeps only whole seconds of the
//! image's stamp (in its name), so the image is stamped with its joint
//! state's stamp. Every sample is labelled with its folder's class
//! (provenance `imported`) in the session's label sidecar. Disparity files
//! are not read.
//!
//! Nothing is written until every sample's files are found and every joint
//! file is read; each session is written under a temporary name in the
//! output directory and renamed when complete, and a failure removes what
//! the import wrote. The input is only read.

mod yaml;

use std::collections::{BTreeMap, HashMap};
use std::fs;
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use selfsense_labeler::store::{Change, LabelStore, sidecar_path};
use selfsense_labeler::{Label, Provenance, Tag};
use selfsense_recorder::record::{Incoming, Payload, RecordConfig, Recording, StopReason};
use selfsense_recorder::ros2msg::{CompressedImage, Header, Image, JointState};
use selfsense_recorder::session::{
    SampleJoin, SessionClass, SessionDescription, is_full_joint_state,
};
use selfsense_recorder::sim::SceneKind;
use selfsense_recorder::topics;
use serde_norway::{Mapping, Value};

use crate::error::{Error, Result};

/// The right eye's topic in the authors' capture node (raw colour).
pub const RIGHT_IMAGE_TOPIC: &str = "/zed/zed_node/right_raw/image_raw_color";
/// The left eye's topic in the authors' capture node (raw colour).
pub const LEFT_IMAGE_TOPIC: &str = "/zed/zed_node/left_raw/image_raw_color";

/// The authors' scene codes and the scenes they name (the paper's Table I).
pub const SCENE_CODES: [(&str, SceneKind); 4] = [
    ("fc", SceneKind::FrontComputers),
    ("ft", SceneKind::FrontTowel),
    ("il", SceneKind::InLab),
    ("fg", SceneKind::FrontGlass),
];

/// The header of the authors' CSV index files.
pub const CSV_HEADER: &str = "right,left,disparity,proprioception";

/// The largest image file read.
pub const MAX_IMAGE_BYTES: u64 = 64 << 20;
/// The largest joint-state file read.
pub const MAX_JOINT_FILE_BYTES: u64 = 1 << 20;
/// The longest line of a CSV index read.
pub const MAX_CSV_LINE_BYTES: u64 = 64 << 10;

const RIGHT_PREFIX: &str = "images_right_";
const LEFT_PREFIX: &str = "images_left_";
const PRO_PREFIX: &str = "pro_";
const RIGHT_TOKEN: &str = "imageright";
const LEFT_TOKEN: &str = "imageleft";
const PRO_TOKEN: &str = "pro";

/// Which ZED eye's images the samples pair with joint states.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Eye {
    /// The right eye: what the authors' network reads.
    #[default]
    Right,
    /// The left eye.
    Left,
}

impl Eye {
    /// The eye's raw image topic.
    #[must_use]
    pub fn topic(self) -> &'static str {
        match self {
            Self::Right => RIGHT_IMAGE_TOPIC,
            Self::Left => LEFT_IMAGE_TOPIC,
        }
    }

    /// The eye's optical frame.
    #[must_use]
    pub fn frame(self) -> &'static str {
        match self {
            Self::Right => topics::RIGHT_OPTICAL_FRAME,
            Self::Left => topics::LEFT_OPTICAL_FRAME,
        }
    }

    /// `right` or `left`.
    #[must_use]
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Right => "right",
            Self::Left => "left",
        }
    }

    fn other(self) -> Self {
        match self {
            Self::Right => Self::Left,
            Self::Left => Self::Right,
        }
    }
}

/// How the JPEG images are stored in the session.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum ImageForm {
    /// `sensor_msgs/CompressedImage` (format `jpeg`) holding the file's
    /// bytes unchanged, on the eye's topic + `/compressed`.
    #[default]
    Compressed,
    /// `sensor_msgs/Image`, decoded to `rgb8`, on the eye's topic.
    Raw,
}

/// What to import and where to.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReferenceOptions {
    /// Directory the sessions and their label sidecars are written into;
    /// it must exist and lie outside the layout.
    pub output_dir: PathBuf,
    /// One of the authors' CSV index files choosing the samples; its paths
    /// are found in the layout by their folder and file name (the absolute
    /// part is the authors' machine). Without one, every right image in
    /// the folders is a sample.
    pub index: Option<PathBuf>,
    /// The eye paired with joint states.
    pub eye: Eye,
    /// Also write the other eye's images (not paired).
    pub other_eye: bool,
    /// How images are stored.
    pub images: ImageForm,
}

impl ReferenceOptions {
    /// Every sample, right eye paired, left eye too, JPEG bytes as they are.
    #[must_use]
    pub fn new(output_dir: PathBuf) -> Self {
        Self {
            output_dir,
            index: None,
            eye: Eye::Right,
            other_eye: true,
            images: ImageForm::Compressed,
        }
    }
}

/// One session an import wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ImportedSession {
    /// The session file.
    pub session: PathBuf,
    /// Its label sidecar.
    pub sidecar: PathBuf,
    /// The layout's folder suffix it came from, e.g. `fcme`.
    pub folder: String,
    /// Its scene, e.g. `front_computers`.
    pub scene: String,
    /// Its class.
    pub class: SessionClass,
    /// Synchronised (and labelled) samples in it.
    pub samples: u64,
}

/// What an import wrote.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReferenceReport {
    /// The sessions, by folder suffix.
    pub sessions: Vec<ImportedSession>,
}

impl ReferenceReport {
    /// Samples over all sessions.
    #[must_use]
    pub fn samples(&self) -> u64 {
        self.sessions.iter().map(|s| s.samples).sum()
    }
}

/// Progress of an import.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Progress {
    /// Samples written so far.
    pub samples_done: u64,
    /// Samples to write.
    pub samples_total: u64,
}

/// Imports the layout in `dir` (the dataset folder holding the
/// `images_right_<scene><class>` folders) as labelled sessions.
///
/// # Errors
/// A folder, image or joint-state file of the layout is missing or does not
/// read, an index row is not a recorded sample, an output file exists, or
/// writing fails; nothing is left in the output directory.
pub fn import_reference_layout(dir: &Path, options: &ReferenceOptions) -> Result<ReferenceReport> {
    import_reference_layout_with(dir, options, &mut |_| {})
}

/// As [`import_reference_layout`], calling `progress` after each sample.
///
/// # Errors
/// As [`import_reference_layout`].
pub fn import_reference_layout_with(
    dir: &Path,
    options: &ReferenceOptions,
    progress: &mut dyn FnMut(Progress),
) -> Result<ReferenceReport> {
    let layout = scan(dir, options)?;
    let plans = plan_outputs(dir, &layout, options)?;
    let samples_total = layout.groups.iter().map(|g| g.samples.len() as u64).sum();
    let mut written = Cleanup::default();
    let mut sessions = Vec::new();
    let mut samples_done = 0;
    for (group, plan) in layout.groups.iter().zip(&plans) {
        let session = write_group(dir, group, plan, options, &mut written, &mut |n| {
            samples_done += n;
            progress(Progress {
                samples_done,
                samples_total,
            });
        })?;
        sessions.push(session);
    }
    written.disarm();
    Ok(ReferenceReport { sessions })
}

/// The class folder suffix.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Class {
    Me,
    Env,
}

impl Class {
    fn session_class(self) -> SessionClass {
        match self {
            Self::Me => SessionClass::SelfInView,
            Self::Env => SessionClass::Environment,
        }
    }

    fn tag(self) -> Tag {
        match self {
            Self::Me => Tag::SelfInView,
            Self::Env => Tag::Environment,
        }
    }
}

/// `fcme` → (`fc`, me).
fn split_group(code: &str) -> Option<(&str, Class)> {
    let (scene, class) = if let Some(scene) = code.strip_suffix("env") {
        (scene, Class::Env)
    } else {
        (code.strip_suffix("me")?, Class::Me)
    };
    (!scene.is_empty()).then_some((scene, class))
}

/// The scene a code names: the paper's scene name, or the code itself.
fn scene_name(code: &str) -> String {
    SCENE_CODES
        .iter()
        .find(|(c, _)| *c == code)
        .map_or_else(|| code.to_owned(), |(_, kind)| kind.name().to_owned())
}

struct Layout {
    groups: Vec<Group>,
}

struct Group {
    /// Folder suffix, e.g. `fcme`.
    code: String,
    scene_code: String,
    class: Class,
    samples: Vec<Sample>,
}

struct Sample {
    right: PathBuf,
    left: PathBuf,
    pro: PathBuf,
    stamp_nanos: u64,
}

impl Sample {
    fn image(&self, eye: Eye) -> &Path {
        match eye {
            Eye::Right => &self.right,
            Eye::Left => &self.left,
        }
    }
}

/// The files of a sample, named from its right image's file name.
fn sample_files(dir: &Path, code: &str, right_name: &str) -> Option<SampleFiles> {
    let stem = right_name.strip_suffix(".jpg")?;
    if !stem.contains(RIGHT_TOKEN) {
        return None;
    }
    let left = format!("{}.jpg", stem.replace(RIGHT_TOKEN, LEFT_TOKEN));
    let pro = format!("{}.yaml", stem.replace(RIGHT_TOKEN, PRO_TOKEN));
    Some((
        dir.join(format!("{RIGHT_PREFIX}{code}")).join(right_name),
        dir.join(format!("{LEFT_PREFIX}{code}")).join(left),
        dir.join(format!("{PRO_PREFIX}{code}")).join(pro),
    ))
}

/// Whether a file in an image folder is one of the layout's images (the
/// organiser's rule: the name ends in `.jpg`, exactly).
#[expect(
    clippy::case_sensitive_file_extension_comparisons,
    reason = "the authors' organiser takes exactly `.jpg`; other files are not samples"
)]
fn is_layout_image(name: &str) -> bool {
    name.ends_with(".jpg")
}

/// A sample's right image, left image and joint-state file.
type SampleFiles = (PathBuf, PathBuf, PathBuf);

/// The whole seconds a file name ends with (`…_1569269855.yaml`).
fn name_secs(path: &Path) -> Option<u64> {
    let stem = path.file_stem()?.to_str()?;
    let (_, secs) = stem.rsplit_once('_')?;
    secs.parse().ok()
}

const NAME_FORM: &str = "<date>_imageright<n>_<secs>.jpg";

/// Finds every sample and reads every joint file; writes nothing.
fn scan(dir: &Path, options: &ReferenceOptions) -> Result<Layout> {
    if !dir.is_dir() {
        return Err(Error::input(
            dir,
            "no such directory; give the dataset folder that holds the images_right_<scene><me|env> folders (the authors' 20190925)",
        ));
    }
    let mut groups: BTreeMap<String, Vec<SampleFiles>> = BTreeMap::new();
    match &options.index {
        None => {
            for code in right_folders(dir)? {
                let folder = dir.join(format!("{RIGHT_PREFIX}{code}"));
                let mut names = Vec::new();
                for entry in fs::read_dir(&folder)
                    .map_err(|e| Error::io("listing the image folder", &folder, e))?
                {
                    let entry =
                        entry.map_err(|e| Error::io("listing the image folder", &folder, e))?;
                    let name = entry.file_name();
                    let Some(name) = name.to_str() else {
                        return Err(Error::input(
                            &entry.path(),
                            "a file name that is not UTF-8; rename or remove it",
                        ));
                    };
                    if is_layout_image(name) {
                        names.push(name.to_owned());
                    }
                }
                if names.is_empty() {
                    return Err(Error::input(
                        &folder,
                        "holds no .jpg images; remove the empty folder group or restore its images",
                    ));
                }
                names.sort();
                let files = groups.entry(code.clone()).or_default();
                for name in names {
                    let sample = sample_files(dir, &code, &name).ok_or_else(|| {
                        Error::input(
                            &folder.join(&name),
                            format!("is not named like the layout's images ({NAME_FORM}); rename or move it out of the folder"),
                        )
                    })?;
                    files.push(sample);
                }
            }
            if groups.is_empty() {
                return Err(Error::input(
                    dir,
                    "holds no images_right_<scene><me|env> folder; give the dataset folder the authors' organiser reads (their 20190925)",
                ));
            }
        }
        Some(index) => {
            for (code, sample) in read_index(dir, index)? {
                groups.entry(code).or_default().push(sample);
            }
        }
    }
    let mut layout = Layout { groups: Vec::new() };
    for (code, files) in groups {
        let (scene_code, class) = split_group(&code).ok_or_else(|| {
            Error::input(
                &dir.join(format!("{RIGHT_PREFIX}{code}")),
                "does not end in me or env, so its class is unknown; rename it to images_right_<scene>me or images_right_<scene>env",
            )
        })?;
        let needs_left = options.other_eye || options.eye == Eye::Left;
        let mut folders = vec![dir.join(format!("{PRO_PREFIX}{code}"))];
        if needs_left {
            folders.push(dir.join(format!("{LEFT_PREFIX}{code}")));
        }
        for folder in folders {
            if !folder.is_dir() {
                let hint = if folder.ends_with(format!("{PRO_PREFIX}{code}")) {
                    "restore it"
                } else {
                    "restore it, or import the right eye alone"
                };
                return Err(Error::input(
                    &folder,
                    format!("is missing: the layout keeps it beside {RIGHT_PREFIX}{code}; {hint}"),
                ));
            }
        }
        let mut samples = Vec::with_capacity(files.len());
        for (right, left, pro) in files {
            for (path, needed) in [(&right, true), (&left, needs_left)] {
                if needed {
                    check_image_file(path)?;
                }
            }
            if !pro.is_file() {
                return Err(Error::input(
                    &pro,
                    format!(
                        "is missing: it holds the joint states of {}; restore it, or move the sample's images out of the layout (as the authors' moveunwantedfiles.py did)",
                        right.display()
                    ),
                ));
            }
            let joints = read_joint_state(&pro)?;
            samples.push(Sample {
                right,
                left,
                pro,
                stamp_nanos: joints.header.stamp.as_nanos(),
            });
        }
        samples.sort_by_key(|s| s.stamp_nanos);
        if let Some(pair) = samples
            .windows(2)
            .find(|w| w[0].stamp_nanos == w[1].stamp_nanos)
        {
            return Err(Error::input(
                &pair[1].pro,
                format!(
                    "has the same stamp as {}: two samples cannot share a stamp; remove the duplicate sample",
                    pair[0].pro.display()
                ),
            ));
        }
        layout.groups.push(Group {
            scene_code: scene_code.to_owned(),
            class,
            code,
            samples,
        });
    }
    Ok(layout)
}

/// Folder suffixes of the `images_right_*` folders in `dir`, sorted.
fn right_folders(dir: &Path) -> Result<Vec<String>> {
    let mut codes = Vec::new();
    for entry in fs::read_dir(dir).map_err(|e| Error::io("listing the layout", dir, e))? {
        let entry = entry.map_err(|e| Error::io("listing the layout", dir, e))?;
        let name = entry.file_name();
        if let Some(code) = name.to_str().and_then(|n| n.strip_prefix(RIGHT_PREFIX))
            && entry.path().is_dir()
        {
            codes.push(code.to_owned());
        }
    }
    codes.sort();
    Ok(codes)
}

fn check_image_file(path: &Path) -> Result<()> {
    let meta = fs::metadata(path).map_err(|e| {
        if e.kind() == std::io::ErrorKind::NotFound {
            Error::input(
                path,
                "is missing; restore it, or move the sample's other files out of the layout (as the authors' moveunwantedfiles.py did)",
            )
        } else {
            Error::io("reading the image", path, e)
        }
    })?;
    if !meta.is_file() || meta.len() == 0 || meta.len() > MAX_IMAGE_BYTES {
        return Err(Error::input(
            path,
            format!(
                "is not an image file the layout holds (empty, not a file, or over {} MiB); replace or remove the sample",
                MAX_IMAGE_BYTES >> 20
            ),
        ));
    }
    Ok(())
}

/// The folder and file name at the end of an index path (its absolute
/// part is the authors' machine).
fn tail(path: &str) -> Option<(&str, &str)> {
    let mut parts = path.rsplit(['/', '\\']).filter(|p| !p.is_empty());
    let file = parts.next()?;
    let folder = parts.next()?;
    Some((folder, file))
}

/// Reads a CSV index: (folder suffix, the sample's files) per row.
fn read_index(dir: &Path, index: &Path) -> Result<Vec<(String, SampleFiles)>> {
    let file = fs::File::open(index).map_err(|e| Error::io("opening the CSV index", index, e))?;
    let mut reader = BufReader::new(file);
    let mut rows = Vec::new();
    let mut seen: HashMap<PathBuf, usize> = HashMap::new();
    let mut line = Vec::new();
    let mut number = 0;
    loop {
        line.clear();
        let read = reader
            .by_ref()
            .take(MAX_CSV_LINE_BYTES + 1)
            .read_until(b'\n', &mut line)
            .map_err(|e| Error::io("reading the CSV index", index, e))?;
        if read == 0 {
            break;
        }
        number += 1;
        if read as u64 > MAX_CSV_LINE_BYTES {
            return Err(Error::input(
                index,
                format!(
                    "line {number} is longer than {MAX_CSV_LINE_BYTES} bytes; is this one of the authors' CSV index files?"
                ),
            ));
        }
        let text = std::str::from_utf8(&line)
            .map_err(|_| Error::input(index, format!("line {number} is not UTF-8 text")))?;
        let text = text.trim_end_matches(['\n', '\r']);
        if number == 1 {
            if text.trim_start_matches('\u{feff}').trim() != CSV_HEADER {
                return Err(Error::input(
                    index,
                    format!(
                        "the first line must be the header `{CSV_HEADER}` the authors' organiser writes"
                    ),
                ));
            }
            continue;
        }
        if text.trim().is_empty() {
            continue;
        }
        let bad = |problem: String| Error::input(index, format!("row {number}: {problem}"));
        let cells = split_csv(text).map_err(bad)?;
        let [right, left, _disparity, pro] = cells.as_slice() else {
            return Err(bad(format!(
                "{} cells; each row names right, left, disparity and proprioception",
                cells.len()
            )));
        };
        let (right_folder, right_name) =
            tail(right).ok_or_else(|| bad(format!("{right:?} is not a path to an image")))?;
        let Some(code) = right_folder.strip_prefix(RIGHT_PREFIX) else {
            return Err(bad(format!(
                "the right image {right:?} is not in an {RIGHT_PREFIX}<scene><me|env> folder"
            )));
        };
        let (r, l, p) = sample_files(dir, code, right_name).ok_or_else(|| {
            bad(format!(
                "the right image {right:?} is not named {NAME_FORM}"
            ))
        })?;
        for (given, derived, column) in [(pro, &p, "proprioception"), (left, &l, "left")] {
            let matches = tail(given)
                .is_some_and(|(folder, name)| derived.ends_with(Path::new(folder).join(name)));
            if !matches {
                return Err(bad(format!(
                    "its {column} {given:?} is not the right image's own (that is {}): a confounding case made by split_into_cases, not a recorded sample; import the folders or a per-scene index (such as 20190925fc.csv) instead",
                    derived.display()
                )));
            }
        }
        if !r.is_file() {
            return Err(bad(format!(
                "the right image {} is not in the layout ({} is missing); restore it, or remove the row",
                right,
                r.display()
            )));
        }
        if let Some(first) = seen.insert(r.clone(), number) {
            return Err(bad(format!("repeats row {first}; remove one of them")));
        }
        rows.push((code.to_owned(), (r, l, p)));
    }
    if rows.is_empty() {
        return Err(Error::input(
            index,
            "names no samples; give an index with rows",
        ));
    }
    Ok(rows)
}

/// Splits one CSV line (Python's `csv` with minimal quoting).
fn split_csv(line: &str) -> std::result::Result<Vec<String>, String> {
    let mut cells = Vec::new();
    let mut cell = String::new();
    let mut chars = line.chars().peekable();
    let mut quoted = false;
    let mut at_start = true;
    while let Some(c) = chars.next() {
        match c {
            '"' if quoted => {
                if chars.peek() == Some(&'"') {
                    chars.next();
                    cell.push('"');
                } else {
                    quoted = false;
                }
            }
            '"' if at_start => quoted = true,
            ',' if !quoted => {
                cells.push(std::mem::take(&mut cell));
                at_start = true;
                continue;
            }
            c => cell.push(c),
        }
        at_start = false;
    }
    if quoted {
        return Err("a quoted cell is never closed".to_owned());
    }
    cells.push(cell);
    Ok(cells)
}

/// Reads one joint-state file of the layout.
fn read_joint_state(path: &Path) -> Result<JointState> {
    let text = read_capped(path, MAX_JOINT_FILE_BYTES, "reading the joint-state file")?;
    let text = String::from_utf8(text).map_err(|_| {
        Error::input(
            path,
            "is not UTF-8 text, so not a joint-state YAML file; restore it or remove the sample",
        )
    })?;
    let value = yaml::parse(&text).map_err(|e| {
        Error::input(
            path,
            format!("is not a joint-state YAML file this importer reads ({e}); restore it or remove the sample"),
        )
    })?;
    let joints = joint_state(&value).map_err(|problem| {
        Error::input(
            path,
            format!(
                "does not hold a sensor_msgs/JointState: {problem}; restore it or remove the sample"
            ),
        )
    })?;
    if let Err(e) = joints.validate() {
        return Err(Error::input(
            path,
            format!("holds a joint state the session cannot store ({e}); fix or remove the sample"),
        ));
    }
    if !is_full_joint_state(&joints.name) {
        let missing: Vec<&str> = topics::BAXTER_JOINT_NAMES
            .iter()
            .copied()
            .filter(|n| !joints.name.iter().any(|j| j == n))
            .collect();
        return Err(Error::input(
            path,
            format!(
                "names {} joints but not Baxter's {} ({} missing): a sample needs the arms' full joint state; remove the sample",
                joints.name.len(),
                missing.join(", "),
                missing.len()
            ),
        ));
    }
    let stamp = joints.header.stamp.as_nanos();
    if stamp == 0 {
        return Err(Error::input(
            path,
            "holds a joint state stamped 0; the sample's time is unknown, so remove it",
        ));
    }
    if let Some(secs) = name_secs(path)
        && secs.abs_diff(stamp / 1_000_000_000) > 1
    {
        return Err(Error::input(
            path,
            format!(
                "is stamped {} s but its name says {secs} s: the file belongs to another sample; restore the right file",
                stamp / 1_000_000_000
            ),
        ));
    }
    Ok(joints)
}

fn read_capped(path: &Path, cap: u64, action: &'static str) -> Result<Vec<u8>> {
    let file = fs::File::open(path).map_err(|e| Error::io(action, path, e))?;
    let mut bytes = Vec::new();
    file.take(cap + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| Error::io(action, path, e))?;
    if bytes.len() as u64 > cap {
        return Err(Error::input(
            path,
            format!(
                "is larger than {} KiB, more than this layout's files hold; is it the right file?",
                cap >> 10
            ),
        ));
    }
    Ok(bytes)
}

/// What kind of YAML value `value` is, for messages.
fn kind(value: &Value) -> &'static str {
    match value {
        Value::Null => "empty (null)",
        Value::Bool(_) => "a boolean",
        Value::Number(_) => "a number",
        Value::String(_) => "a string",
        Value::Sequence(_) => "a sequence",
        Value::Mapping(_) => "a mapping",
        Value::Tagged(_) => "a tagged value",
    }
}

/// A ROS 1 message's fields in `slots` order: from `PyYAML`'s object form
/// (a mapping whose `state` lists the slots, or holds them by name) or a
/// plain mapping of the slots.
fn fields<'a>(
    value: &'a Value,
    slots: &[&str],
    what: &str,
) -> std::result::Result<Vec<&'a Value>, String> {
    let Value::Mapping(map) = value else {
        return Err(format!("{what} is {}, not a message", kind(value)));
    };
    let by_name = |map: &'a Mapping| -> std::result::Result<Vec<&'a Value>, String> {
        slots
            .iter()
            .map(|slot| {
                map.get(*slot)
                    .ok_or_else(|| format!("{what} has no {slot}"))
            })
            .collect()
    };
    match map.get("state") {
        Some(state) if !slots.iter().any(|slot| map.contains_key(*slot)) => match state {
            Value::Sequence(items) if items.len() == slots.len() => Ok(items.iter().collect()),
            Value::Sequence(items) => Err(format!(
                "{what}'s state lists {} values, not the {} of {}",
                items.len(),
                slots.len(),
                slots.join(", ")
            )),
            Value::Mapping(state) => by_name(state),
            other => Err(format!("{what}'s state is {}", kind(other))),
        },
        _ => by_name(map),
    }
}

fn integer(value: &Value, what: &str) -> std::result::Result<u64, String> {
    match value {
        Value::Number(n) => n
            .as_u64()
            .ok_or_else(|| format!("{what} is {n}, not a whole number of at least 0")),
        Value::String(text) => Err(format!("{what} is the string {text:?}, not a number")),
        other => Err(format!("{what} is {}, not a number", kind(other))),
    }
}

fn float(value: &Value, what: &str) -> std::result::Result<f64, String> {
    match value {
        Value::Number(n) => n
            .as_f64()
            .ok_or_else(|| format!("{what} is {n}, not a number")),
        Value::String(text) => Err(format!("{what} is the string {text:?}, not a number")),
        other => Err(format!("{what} is {}, not a number", kind(other))),
    }
}

fn floats(value: &Value, what: &str) -> std::result::Result<Vec<f64>, String> {
    match value {
        Value::Sequence(items) => items
            .iter()
            .enumerate()
            .map(|(i, item)| float(item, &format!("{what}[{i}]")))
            .collect(),
        other => Err(format!("{what} is {}, not a list of numbers", kind(other))),
    }
}

/// The `sensor_msgs/JointState` in a parsed joint-state file.
fn joint_state(value: &Value) -> std::result::Result<JointState, String> {
    let f = fields(
        value,
        &["header", "name", "position", "velocity", "effort"],
        "the message",
    )?;
    let h = fields(f[0], &["seq", "stamp", "frame_id"], "the header")?;
    let (secs, nsecs) = match fields(h[1], &["secs", "nsecs"], "the stamp") {
        Ok(t) => (t[0], t[1]),
        Err(first) => match fields(h[1], &["sec", "nanosec"], "the stamp") {
            Ok(t) => (t[0], t[1]),
            Err(_) => return Err(first),
        },
    };
    let secs = integer(secs, "the stamp's seconds")?;
    let nsecs = integer(nsecs, "the stamp's nanoseconds")?;
    if nsecs >= 1_000_000_000 || secs > i32::MAX as u64 {
        return Err(format!("the stamp {secs} s {nsecs} ns is out of range"));
    }
    let Value::String(frame_id) = h[2] else {
        return Err(format!(
            "the header's frame_id is {}, not a string",
            kind(h[2])
        ));
    };
    let name = match f[1] {
        Value::Sequence(items) => items
            .iter()
            .enumerate()
            .map(|(i, item)| match item {
                Value::String(text) => Ok(text.clone()),
                other => Err(format!("name[{i}] is {}, not a joint name", kind(other))),
            })
            .collect::<std::result::Result<Vec<_>, _>>()?,
        other => {
            return Err(format!(
                "name is {}, not a list of joint names",
                kind(other)
            ));
        }
    };
    Ok(JointState {
        header: Header::new(secs * 1_000_000_000 + nsecs, frame_id),
        name,
        position: floats(f[2], "position")?,
        velocity: floats(f[3], "velocity")?,
        effort: floats(f[4], "effort")?,
    })
}

/// Where one group's session goes.
struct Plan {
    session: PathBuf,
    temp: PathBuf,
}

fn plan_outputs(dir: &Path, layout: &Layout, options: &ReferenceOptions) -> Result<Vec<Plan>> {
    let out = &options.output_dir;
    if !out.is_dir() {
        return Err(Error::input(
            out,
            "the output directory does not exist; create it first",
        ));
    }
    let canonical = |p: &Path| fs::canonicalize(p).map_err(|e| Error::io("resolving", p, e));
    if canonical(out)?.starts_with(canonical(dir)?) {
        return Err(Error::input(
            out,
            format!(
                "lies inside the layout {}, which an import only reads; choose an output directory outside it",
                dir.display()
            ),
        ));
    }
    let mut plans: Vec<Plan> = Vec::new();
    for group in &layout.groups {
        let name = format!(
            "{}_{}.mcap",
            scene_name(&group.scene_code),
            group.class.session_class().as_str()
        );
        let session = out.join(&name);
        let temp = out.join(format!(".{name}.importing"));
        if plans.iter().any(|p| p.session == session) {
            return Err(Error::input(
                &session,
                "two folder groups would both be written here; rename one of their scene codes",
            ));
        }
        for path in [&session, &sidecar_path(&session)] {
            if path.exists() {
                return Err(Error::input(
                    path,
                    "exists already and an import never replaces a file; remove it or import into another directory",
                ));
            }
        }
        for path in [&temp, &sidecar_path(&temp)] {
            if path.exists() {
                return Err(Error::input(
                    path,
                    "is left from an import that did not finish; remove it, then import again",
                ));
            }
        }
        plans.push(Plan { session, temp });
    }
    Ok(plans)
}

/// Files this import created, removed unless the import completes.
#[derive(Default)]
struct Cleanup {
    files: Vec<PathBuf>,
}

impl Cleanup {
    fn add(&mut self, path: PathBuf) {
        self.files.push(path);
    }

    fn forget(&mut self, path: &Path) {
        self.files.retain(|p| p != path);
    }

    fn disarm(&mut self) {
        self.files.clear();
    }
}

impl Drop for Cleanup {
    fn drop(&mut self) {
        for path in self.files.iter().rev() {
            if let Err(e) = fs::remove_file(path)
                && e.kind() != std::io::ErrorKind::NotFound
            {
                tracing::warn!(
                    "could not remove {} after the failed import: {e}",
                    path.display()
                );
            }
        }
    }
}

fn rename(from: &Path, to: &Path) -> Result<()> {
    fs::rename(from, to).map_err(|e| Error::io("renaming the finished import", to, e))
}

fn description(dir: &Path, group: &Group, options: &ReferenceOptions) -> SessionDescription {
    let class = group.class.session_class();
    let mut d = SessionDescription::new(&scene_name(&group.scene_code), class);
    d.note = format!(
        "imported from the authors' reference layout (cvas-ug/towards-sa): {}",
        dir.join(format!("{RIGHT_PREFIX}{}", group.code)).display()
    );
    let dataset = dir
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    for (key, value) in [
        ("import.layout", "reference".to_owned()),
        ("reference.dataset", dataset),
        ("reference.folder", group.code.clone()),
        ("reference.scene_code", group.scene_code.clone()),
        ("reference.eye", options.eye.as_str().to_owned()),
    ] {
        d.meta.insert(key.to_owned(), value);
    }
    if let Some(index) = &options.index {
        d.meta
            .insert("reference.index".to_owned(), index.display().to_string());
    }
    d
}

fn image_payload(path: &Path, eye: Eye, stamp_nanos: u64, form: ImageForm) -> Result<Payload> {
    let bytes = read_capped(path, MAX_IMAGE_BYTES, "reading the image")?;
    if !bytes.starts_with(&[0xFF, 0xD8, 0xFF]) {
        return Err(Error::input(
            path,
            "is not a JPEG file (it lacks JPEG's start-of-image marker); restore it or remove the sample",
        ));
    }
    let header = Header::new(stamp_nanos, eye.frame());
    Ok(match form {
        ImageForm::Compressed => Payload::CompressedImage(CompressedImage {
            header,
            format: "jpeg".to_owned(),
            data: bytes,
        }),
        ImageForm::Raw => {
            let rgb = image::load_from_memory_with_format(&bytes, image::ImageFormat::Jpeg)
                .map_err(|e| {
                    Error::input(
                        path,
                        format!("is a JPEG file that does not decode ({e}); restore it or remove the sample"),
                    )
                })?
                .to_rgb8();
            let (width, height) = rgb.dimensions();
            Payload::Image(Image {
                header,
                height,
                width,
                encoding: "rgb8".to_owned(),
                is_bigendian: 0,
                step: width * 3,
                data: rgb.into_raw(),
            })
        }
    })
}

fn image_topic(eye: Eye, form: ImageForm) -> Arc<str> {
    match form {
        ImageForm::Compressed => format!("{}/compressed", eye.topic()).into(),
        ImageForm::Raw => eye.topic().into(),
    }
}

/// Writes one group's session and labels under their temporary names,
/// then renames them.
fn write_group(
    dir: &Path,
    group: &Group,
    plan: &Plan,
    options: &ReferenceOptions,
    cleanup: &mut Cleanup,
    progress: &mut dyn FnMut(u64),
) -> Result<ImportedSession> {
    let description = description(dir, group, options);
    let session_id = description.session_id.clone();
    let sync_topic = image_topic(options.eye, options.images);
    let other_topic = image_topic(options.eye.other(), options.images);
    let joint_topic: Arc<str> = topics::JOINT_STATES.into();
    let mut config = RecordConfig::new(plan.temp.clone(), description);
    config.sync_image_topic = sync_topic.to_string();
    config.joint_topic = joint_topic.to_string();
    cleanup.add(plan.temp.clone());
    let recording = Recording::start(config)?;
    let feeder = recording.feeder();
    let offered = (|| -> Result<()> {
        for sample in &group.samples {
            if recording.is_finished() {
                // The writer stopped on its own (a failed write): its
                // summary says why.
                return Ok(());
            }
            let joints = read_joint_state(&sample.pro)?;
            let stamp = joints.header.stamp.as_nanos();
            if stamp != sample.stamp_nanos {
                return Err(Error::input(
                    &sample.pro,
                    "changed while it was being imported; import again when nothing writes to the layout",
                ));
            }
            let image = image_payload(
                sample.image(options.eye),
                options.eye,
                stamp,
                options.images,
            )?;
            let other = if options.other_eye {
                let eye = options.eye.other();
                Some(image_payload(
                    sample.image(eye),
                    eye,
                    stamp,
                    options.images,
                )?)
            } else {
                None
            };
            for (topic, payload) in [
                (&joint_topic, Some(Payload::JointState(joints))),
                (&sync_topic, Some(image)),
                (&other_topic, other),
            ] {
                if let Some(payload) = payload {
                    feeder.offer_waiting(Incoming {
                        topic: Arc::clone(topic),
                        receive_nanos: stamp,
                        payload,
                    });
                }
            }
            progress(1);
        }
        Ok(())
    })();
    drop(feeder);
    if offered.is_err() {
        recording.request_stop();
    }
    let summary = recording.finish()?;
    offered?;
    let expected = group.samples.len() as u64;
    let status = &summary.status;
    if summary.stop_reason != StopReason::SourceEnded
        || status.samples != expected
        || status.dropped() != 0
        || status.malformed() != 0
    {
        let why = match &summary.stop_reason {
            StopReason::WriteFailed(note) => note.clone(),
            StopReason::LowDiskSpace { free_bytes } => format!(
                "the output's disk fell to {:.0} MB free",
                *free_bytes as f64 / 1e6
            ),
            _ => format!(
                "{} of {expected} samples were paired ({} messages dropped, {} malformed)",
                status.samples,
                status.dropped(),
                status.malformed()
            ),
        };
        return Err(Error::input(
            &plan.session,
            format!("could not be written completely: {why}; nothing was kept"),
        ));
    }
    // The samples as the session file has them: every one must be a
    // layout sample, so that the labels key onto them.
    let mut stamps = Vec::with_capacity(group.samples.len());
    let mut join = SampleJoin::open(&plan.temp)?;
    for sample in join.by_ref() {
        stamps.push(sample?.stamp_nanos);
    }
    let layout_stamps: Vec<u64> = group.samples.iter().map(|s| s.stamp_nanos).collect();
    stamps.sort_unstable();
    if stamps != layout_stamps {
        return Err(Error::input(
            &plan.session,
            "the written session's samples are not the layout's; nothing was kept",
        ));
    }
    let tag = group.class.tag();
    let labels: Vec<Label> = layout_stamps
        .iter()
        .map(|&stamp_nanos| Label {
            stamp_nanos,
            tag,
            confidence: Label::MAX_CONFIDENCE,
            provenance: Provenance::Imported,
            image_self: None,
            proprio_self: None,
            coverage: None,
        })
        .collect();
    let temp_sidecar = sidecar_path(&plan.temp);
    cleanup.add(temp_sidecar.clone());
    let label_error = |e: selfsense_labeler::Error| {
        Error::input(
            &temp_sidecar,
            format!("saving the imported labels failed: {e}"),
        )
    };
    let mut store = LabelStore::open(&temp_sidecar, &session_id).map_err(label_error)?;
    let note = format!(
        "imported from the reference layout's {} folders ({})",
        group.code,
        tag.as_str()
    );
    store
        .apply(Change::new(Provenance::Imported, &note, labels))
        .map_err(label_error)?;
    drop(store);
    let sidecar = sidecar_path(&plan.session);
    cleanup.add(sidecar.clone());
    rename(&temp_sidecar, &sidecar)?;
    cleanup.forget(&temp_sidecar);
    cleanup.add(plan.session.clone());
    rename(&plan.temp, &plan.session)?;
    cleanup.forget(&plan.temp);
    Ok(ImportedSession {
        session: plan.session.clone(),
        sidecar,
        folder: group.code.clone(),
        scene: scene_name(&group.scene_code),
        class: group.class.session_class(),
        samples: expected,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn joint_file(body: &str) -> std::result::Result<JointState, String> {
        joint_state(&yaml::parse(body).map_err(|e| e.to_string())?)
    }

    #[test]
    fn group_codes_split_into_scene_and_class() {
        assert_eq!(split_group("fcme"), Some(("fc", Class::Me)));
        assert_eq!(split_group("ilenv"), Some(("il", Class::Env)));
        assert_eq!(split_group("me"), None);
        assert_eq!(split_group("fcx"), None);
        assert_eq!(scene_name("ft"), "front_towel");
        assert_eq!(scene_name("garden"), "garden");
    }

    #[test]
    fn counterparts_follow_the_organisers_renaming() {
        let (r, l, p) = sample_files(
            Path::new("/d"),
            "fcme",
            "20190923_imageright1000_1569269855.jpg",
        )
        .unwrap();
        assert_eq!(
            r,
            Path::new("/d/images_right_fcme/20190923_imageright1000_1569269855.jpg")
        );
        assert_eq!(
            l,
            Path::new("/d/images_left_fcme/20190923_imageleft1000_1569269855.jpg")
        );
        assert_eq!(p, Path::new("/d/pro_fcme/20190923_pro1000_1569269855.yaml"));
        assert!(sample_files(Path::new("/d"), "fcme", "photo.jpg").is_none());
        assert_eq!(name_secs(&p), Some(1_569_269_855));
        assert_eq!(
            tail("/home/ali/Pytorchwork/20190925/pro_fcme/x.yaml"),
            Some(("pro_fcme", "x.yaml"))
        );
    }

    #[test]
    fn csv_cells_follow_minimal_quoting() {
        assert_eq!(split_csv("a,b,,d").unwrap(), ["a", "b", "", "d"]);
        assert_eq!(split_csv("\"a,b\",\"c\"\"d\"").unwrap(), ["a,b", "c\"d"]);
        assert!(split_csv("\"open").is_err());
    }

    #[test]
    fn reads_both_forms_of_joint_state() {
        let object = "!!python/object/new:sensor_msgs.msg._JointState.JointState\nstate:\n- !!python/object/new:std_msgs.msg._Header.Header\n  state:\n  - 5\n  - !!python/object/new:genpy.rostime.Time\n    state: [12, 34]\n  - ''\n- [a, b]\n- !!python/tuple [1.5, -2.0e-05]\n- !!python/tuple []\n- !!python/tuple [3, 4]\n";
        let j = joint_file(object).unwrap();
        assert_eq!(j.header.stamp.as_nanos(), 12_000_000_034);
        assert_eq!(j.name, ["a", "b"]);
        assert_eq!(j.position, [1.5, -2.0e-05]);
        assert!(j.velocity.is_empty());
        assert_eq!(j.effort, [3.0, 4.0]);
        let plain = "header:\n  seq: 5\n  stamp:\n    secs: 12\n    nsecs: 34\n  frame_id: ''\nname: ['a', 'b']\nposition: [1.5, -2.0e-05]\nvelocity: []\neffort: [3.0, 4.0]\n";
        assert_eq!(joint_file(plain).unwrap(), j);
        let block = "!!python/object/new:sensor_msgs.msg._JointState.JointState\nstate:\n- !!python/object/new:std_msgs.msg._Header.Header\n  state:\n  - 5\n  - !!python/object/new:genpy.rostime.Time\n    state:\n    - 12\n    - 34\n  - ''\n- - a\n  - b\n- !!python/tuple\n  - 1.5\n  - -2.0e-05\n- !!python/tuple []\n- !!python/tuple\n  - 3\n  - 4\n";
        assert_eq!(joint_file(block).unwrap(), j);
        let flow = "!!python/object/new:sensor_msgs.msg._JointState.JointState {state: [!!python/object/new:std_msgs.msg._Header.Header {state: [5, !!python/object/new:genpy.rostime.Time {state: [12, 34]}, '']}, [a, b], !!python/tuple [1.5,\n  -2.0e-05], !!python/tuple [], !!python/tuple [3, 4]]}\n";
        assert_eq!(joint_file(flow).unwrap(), j);
        let ros2_stamp = plain.replace("secs: 12\n    nsecs: 34", "sec: 12\n    nanosec: 34");
        assert_eq!(joint_file(&ros2_stamp).unwrap(), j);
    }

    #[test]
    fn a_joint_file_that_does_not_parse_names_its_line() {
        let e = joint_file("header:\n  seq: 5\n  stamp: {secs: 12, nsecs: 34\nname: [a]\n")
            .unwrap_err();
        assert!(
            e.starts_with("line 4: ") && e.contains("flow mapping at line 3 column 10"),
            "{e}"
        );
        let e = joint_file("header:\n  seq: 5\n  stamp: {secs: 12, nsecs: 34\n").unwrap_err();
        assert!(
            e.starts_with("line 3: a { mapping opened at line 3 column 10 is never closed"),
            "{e}"
        );
        let e = joint_file("header:\n  seq: 5\n   stamp: 1\n").unwrap_err();
        assert!(e.starts_with("line 3: "), "{e}");
    }

    #[test]
    fn names_what_is_wrong_with_a_joint_state() {
        for (body, needle) in [
            (
                "!!python/object/new:stereo_msgs.msg._DisparityImage.DisparityImage\nstate: [h, i, 700.0, 0.12, r, 0.0, 100.0, 0.125]\n",
                "the message's state lists 8 values, not the 5 of header",
            ),
            (
                "header: 1\nname: []\nposition: []\nvelocity: []\neffort: []\n",
                "the header is a number, not a message",
            ),
            (
                "header:\n  seq: 1\n  stamp: {secs: 1, nsecs: 2}\n  frame_id: ''\nname: [a]\nposition: ['1.5']\nvelocity: []\neffort: []\n",
                "position[0] is the string \"1.5\"",
            ),
            (
                "header:\n  seq: 1\n  stamp: {secs: 1, nsecs: 2}\n  frame_id: ''\nname: [a]\nposition: [inf]\nvelocity: []\neffort: []\n",
                "position[0] is the string \"inf\"",
            ),
            (
                "header:\n  seq: 1\n  stamp: {secs: -1, nsecs: 2}\n  frame_id: ''\nname: [a]\nposition: []\nvelocity: []\neffort: []\n",
                "seconds is -1, not a whole number",
            ),
            (
                "header:\n  seq: 1\n  stamp: {secs: 1, nsecs: 2}\n  frame_id: ''\nname: [a, 3]\nposition: []\nvelocity: []\neffort: []\n",
                "name[1] is a number, not a joint name",
            ),
            (
                "header:\n  seq: 1\n  stamp: {secs: 1, nsecs: 2000000000}\n  frame_id: ''\nname: []\nposition: []\nvelocity: []\neffort: []\n",
                "out of range",
            ),
            ("name: []\n", "has no header"),
        ] {
            let e = joint_file(body).unwrap_err();
            assert!(e.contains(needle), "{body:?}: {e}");
        }
        let nan = joint_file("header:\n  seq: 1\n  stamp: {secs: 1, nsecs: 2}\n  frame_id: ''\nname: [a]\nposition: [.nan]\nvelocity: []\neffort: []\n").unwrap();
        assert!(
            nan.validate().is_err(),
            "a NaN reads, and validation refuses it"
        );
    }
}
