//! The review window's state and what its keys do, apart from drawing: a
//! cursor over the samples, a selection, tagging (one change in the label
//! store per action, saved before the action returns), jumps, undo and redo,
//! and the view file that brings a reopened session back to where it was.

use std::ops::RangeInclusive;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};
use crate::label::{Label, Provenance, Tag};
use crate::store::{Change, LabelStore, sidecar_path};
use crate::ui::index::SampleIndex;

/// Below this confidence a label is worth a second look (`N`).
pub const DEFAULT_LOW_CONFIDENCE: f32 = 0.75;

/// Why a sample deserves a look.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Attention {
    /// The label disagrees with the simulator's ground truth.
    Truth,
    /// The label disagrees with the model's prediction.
    Prediction,
    /// The label's confidence is low.
    LowConfidence,
    /// The sample has no label yet.
    Unlabelled,
}

impl Attention {
    /// A few words for the status line.
    #[must_use]
    pub fn describe(self) -> &'static str {
        match self {
            Self::Truth => "disagrees with the ground truth",
            Self::Prediction => "disagrees with the model",
            Self::LowConfidence => "low confidence",
            Self::Unlabelled => "not labelled",
        }
    }
}

/// Where the window was, saved beside the labels.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, Deserialize)]
struct View {
    cursor_stamp_nanos: u64,
    anchor_stamp_nanos: Option<u64>,
}

/// `SESSION.mcap.labels.view.json`.
#[must_use]
pub fn view_path(session: &Path) -> PathBuf {
    let mut name = sidecar_path(session)
        .file_name()
        .unwrap_or_default()
        .to_os_string();
    name.push(".view.json");
    session.with_file_name(name)
}

/// The state of a review.
pub struct Review {
    index: Arc<SampleIndex>,
    store: LabelStore,
    labels: Vec<Option<Label>>,
    predictions: Option<Vec<Option<(Tag, f32)>>>,
    cursor: usize,
    anchor: Option<usize>,
    brush: Option<Tag>,
    low_confidence: f32,
    /// Bumped whenever a label changes (for what the window caches).
    version: u64,
    saved_view: Option<View>,
}

impl Review {
    /// Opens the labels of the indexed session; `predictions` are a model's
    /// outputs in the label exchange format (`tag`, `confidence`).
    pub fn open(index: Arc<SampleIndex>, predictions: Option<&[Label]>) -> Result<Self> {
        let store = LabelStore::open(&sidecar_path(&index.path), &index.description.session_id)?;
        // Labels an older version saved without a confidence: the error says
        // how to undo them.
        store.check_labels()?;
        let predictions = predictions.map(|p| {
            let by_stamp: std::collections::HashMap<u64, (Tag, f32)> = p
                .iter()
                .map(|l| (l.stamp_nanos, (l.tag, l.confidence)))
                .collect();
            index
                .samples
                .iter()
                .map(|s| by_stamp.get(&s.stamp_nanos).copied())
                .collect()
        });
        let mut review = Self {
            labels: Vec::new(),
            predictions,
            cursor: 0,
            anchor: None,
            brush: None,
            low_confidence: DEFAULT_LOW_CONFIDENCE,
            version: 0,
            saved_view: None,
            index,
            store,
        };
        review.reload_labels();
        review.restore_view();
        Ok(review)
    }

    fn reload_labels(&mut self) {
        let current = self.store.current();
        self.labels = self
            .index
            .samples
            .iter()
            .map(|s| current.get(&s.stamp_nanos).cloned())
            .collect();
        self.version += 1;
    }

    fn restore_view(&mut self) {
        let Ok(text) = std::fs::read_to_string(view_path(&self.index.path)) else {
            return;
        };
        // A view file that cannot be read is only a lost position.
        let Ok(view) = serde_json::from_str::<View>(&text) else {
            return;
        };
        if let Some(i) = self.index.find(view.cursor_stamp_nanos) {
            self.cursor = i;
            self.anchor = view.anchor_stamp_nanos.and_then(|s| self.index.find(s));
        }
        self.saved_view = Some(view);
    }

    /// Saves the position and selection when they changed (atomically:
    /// written beside, then renamed over).
    pub fn save_view(&mut self) -> Result<()> {
        let view = View {
            cursor_stamp_nanos: self.index.samples[self.cursor].stamp_nanos,
            anchor_stamp_nanos: self.anchor.map(|a| self.index.samples[a].stamp_nanos),
        };
        if self.saved_view.as_ref() == Some(&view) {
            return Ok(());
        }
        let path = view_path(&self.index.path);
        let tmp = path.with_extension("json.partial");
        let text =
            serde_json::to_string(&view).map_err(|e| Error::InvalidArgument(e.to_string()))?;
        std::fs::write(&tmp, text)
            .and_then(|()| std::fs::rename(&tmp, &path))
            .map_err(|e| Error::io("saving the review position", &path, e))?;
        self.saved_view = Some(view);
        Ok(())
    }

    /// The session's index.
    #[must_use]
    pub fn index(&self) -> &Arc<SampleIndex> {
        &self.index
    }

    /// The label store.
    #[must_use]
    pub fn store(&self) -> &LabelStore {
        &self.store
    }

    /// Number of samples.
    #[must_use]
    pub fn len(&self) -> usize {
        self.index.len()
    }

    /// Whether there are none (never for an opened review).
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.index.is_empty()
    }

    /// The current sample.
    #[must_use]
    pub fn cursor(&self) -> usize {
        self.cursor
    }

    /// The selected range (anchor to cursor), when there is one.
    #[must_use]
    pub fn selection(&self) -> Option<RangeInclusive<usize>> {
        self.anchor.map(|a| a.min(self.cursor)..=a.max(self.cursor))
    }

    /// The tag `S`/`E` last applied, which `Shift`+arrows extend.
    #[must_use]
    pub fn brush(&self) -> Option<Tag> {
        self.brush
    }

    /// Label of sample `i`.
    #[must_use]
    pub fn label(&self, i: usize) -> Option<&Label> {
        self.labels.get(i).and_then(Option::as_ref)
    }

    /// The model's prediction for sample `i`, when predictions were given.
    #[must_use]
    pub fn prediction(&self, i: usize) -> Option<(Tag, f32)> {
        self.predictions
            .as_ref()
            .and_then(|p| p.get(i).copied().flatten())
    }

    /// Whether predictions were given.
    #[must_use]
    pub fn has_predictions(&self) -> bool {
        self.predictions.is_some()
    }

    /// Ground truth of sample `i` (simulator sessions).
    #[must_use]
    pub fn truth(&self, i: usize) -> Option<Tag> {
        self.index
            .samples
            .get(i)
            .and_then(|s| s.truth)
            .map(|t| if t { Tag::SelfInView } else { Tag::Environment })
    }

    /// Changes with every label change.
    #[must_use]
    pub fn version(&self) -> u64 {
        self.version
    }

    /// Sets the confidence below which `N` stops.
    pub fn set_low_confidence(&mut self, threshold: f32) {
        self.low_confidence = threshold;
    }

    /// Why sample `i` deserves a look, most serious first.
    #[must_use]
    pub fn attention(&self, i: usize) -> Option<Attention> {
        let Some(label) = self.label(i) else {
            return Some(Attention::Unlabelled);
        };
        if self.truth(i).is_some_and(|t| t != label.tag) {
            Some(Attention::Truth)
        } else if self.prediction(i).is_some_and(|(t, _)| t != label.tag) {
            Some(Attention::Prediction)
        } else if label.provenance != Provenance::Manual && label.confidence < self.low_confidence {
            Some(Attention::LowConfidence)
        } else {
            None
        }
    }

    /// Moves the cursor by `delta` samples and drops the selection.
    pub fn step(&mut self, delta: isize) {
        self.anchor = None;
        self.cursor = self.clamp(self.cursor as isize + delta);
    }

    /// Moves the cursor to sample `i` and drops the selection.
    pub fn seek(&mut self, i: usize) {
        self.anchor = None;
        self.cursor = i.min(self.len() - 1);
    }

    /// Starts a selection at `i` (a press on the timeline).
    pub fn select_from(&mut self, i: usize) {
        self.cursor = i.min(self.len() - 1);
        self.anchor = Some(self.cursor);
    }

    /// Moves the selection's free end to `i` (a drag on the timeline).
    pub fn select_to(&mut self, i: usize) {
        if self.anchor.is_none() {
            self.anchor = Some(self.cursor);
        }
        self.cursor = i.min(self.len() - 1);
    }

    /// Drops the selection.
    pub fn clear_selection(&mut self) {
        self.anchor = None;
    }

    fn clamp(&self, i: isize) -> usize {
        i.clamp(0, self.len() as isize - 1) as usize
    }

    /// Tags the selection, or the current sample, as `tag` (one change,
    /// saved before this returns); `tag` becomes the brush. Returns how
    /// many labels changed.
    pub fn tag(&mut self, tag: Tag) -> Result<usize> {
        self.brush = Some(tag);
        let range = self.selection().unwrap_or(self.cursor..=self.cursor);
        self.tag_range(range, tag)
    }

    /// `Shift`+arrow: extends the selection by `delta` and tags all of it
    /// with the brush (the current sample's tag when nothing was tagged yet).
    pub fn extend(&mut self, delta: isize) -> Result<usize> {
        if self.anchor.is_none() {
            self.anchor = Some(self.cursor);
        }
        let brush = self
            .brush
            .or_else(|| self.label(self.cursor).map(|l| l.tag))
            .unwrap_or(Tag::SelfInView);
        self.brush = Some(brush);
        self.cursor = self.clamp(self.cursor as isize + delta);
        let range = self.selection().unwrap_or(self.cursor..=self.cursor);
        self.tag_range(range, brush)
    }

    fn tag_range(&mut self, range: RangeInclusive<usize>, tag: Tag) -> Result<usize> {
        let labels: Vec<Label> = range
            .filter(|&i| {
                self.label(i)
                    .is_none_or(|l| l.tag != tag || l.provenance != Provenance::Manual)
            })
            .map(|i| {
                let before = self.label(i);
                Label {
                    stamp_nanos: self.index.samples[i].stamp_nanos,
                    tag,
                    confidence: 1.0,
                    provenance: Provenance::Manual,
                    // What the kinematics said stays a fact about the sample.
                    image_self: before.and_then(|l| l.image_self),
                    proprio_self: before.and_then(|l| l.proprio_self),
                    coverage: before.and_then(|l| l.coverage),
                }
            })
            .collect();
        let n = labels.len();
        if n == 0 {
            return Ok(0);
        }
        let note = if n == 1 {
            format!("tagged 1 sample {tag}")
        } else {
            format!("tagged {n} samples {tag}")
        };
        self.store
            .apply(Change::new(Provenance::Manual, &note, labels))?;
        self.reload_labels();
        Ok(n)
    }

    /// Undoes the last change in effect (automatic labels included).
    pub fn undo(&mut self) -> Result<u64> {
        let id = self.store.undo()?;
        self.reload_labels();
        Ok(id)
    }

    /// Redoes the last undone change.
    pub fn redo(&mut self) -> Result<u64> {
        let id = self.store.redo()?;
        self.reload_labels();
        Ok(id)
    }

    fn tag_at(&self, i: usize) -> Option<Tag> {
        self.label(i).map(|l| l.tag)
    }

    /// `]`: the first sample of the next segment (a run of one tag).
    pub fn next_boundary(&mut self) {
        let here = self.tag_at(self.cursor);
        let to = (self.cursor + 1..self.len())
            .find(|&i| self.tag_at(i) != here)
            .unwrap_or(self.len() - 1);
        self.seek(to);
    }

    /// `[`: the first sample of this segment, or of the previous one when
    /// already there.
    pub fn previous_boundary(&mut self) {
        let mut i = self.cursor;
        if i > 0 && self.tag_at(i - 1) != self.tag_at(i) {
            i -= 1;
        }
        let here = self.tag_at(i);
        while i > 0 && self.tag_at(i - 1) == here {
            i -= 1;
        }
        self.seek(i);
    }

    /// `N`: the next sample (after the cursor, wrapping) that deserves a
    /// look; `None` when none does.
    pub fn next_attention(&mut self, forward: bool) -> Option<Attention> {
        let n = self.len();
        let found = (1..n)
            .map(|k| {
                if forward {
                    (self.cursor + k) % n
                } else {
                    (self.cursor + n - k) % n
                }
            })
            .find_map(|i| self.attention(i).map(|a| (i, a)));
        let (i, attention) = found?;
        self.seek(i);
        Some(attention)
    }

    /// Counts of samples needing a look, by kind.
    #[must_use]
    pub fn attention_counts(&self) -> [(Attention, usize); 4] {
        let mut counts = [
            (Attention::Truth, 0),
            (Attention::Prediction, 0),
            (Attention::LowConfidence, 0),
            (Attention::Unlabelled, 0),
        ];
        for i in 0..self.len() {
            if let Some(a) = self.attention(i)
                && let Some(slot) = counts.iter_mut().find(|(k, _)| *k == a)
            {
                slot.1 += 1;
            }
        }
        counts
    }
}

impl Drop for Review {
    fn drop(&mut self) {
        if let Err(e) = self.save_view() {
            tracing::warn!("{e}");
        }
    }
}
