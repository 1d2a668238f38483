//! A recording as the pipeline's input: the device frames and truth a recorded run's sim
//! handed over, loaded whole before the run (no file reading or decompression on the
//! real-time path), for the sim to hand over again at the sample clock.

use super::scan_recording;
use crate::record::Record;
use dimu_runtime::messages::{DeviceFrame, DeviceReadingRecord, FRAME_READINGS, TruthMsg};
use std::ops::Range;
use std::path::Path;

/// One recorded frame, its readings in [`RecordedInput::readings`].
#[derive(Debug, Clone)]
struct Frame {
    sample_index: u64,
    time_s: f64,
    flags: u32,
    readings: Range<usize>,
}

/// A recording's device frames and truth, in sample order (about 300 B a sample).
#[derive(Debug, Clone, Default)]
pub struct RecordedInput {
    frames: Vec<Frame>,
    readings: Vec<DeviceReadingRecord>,
    truth: Vec<TruthMsg>,
    /// The recorded run's scenario.
    pub scenario_toml: String,
}

impl RecordedInput {
    /// Loads the recording at `path` (a `run.mcap`); why not, in words.
    pub fn load(path: &Path) -> Result<RecordedInput, String> {
        let mut frames = std::collections::BTreeMap::new();
        let mut truth = std::collections::BTreeMap::new();
        let recording = scan_recording(path, &mut |r| match r {
            Record::DeviceFrame(f) => {
                frames.entry(f.sample_index).or_insert(f);
            }
            Record::Truth(t) => {
                truth.entry(t.sample_index).or_insert(*t);
            }
            _ => {}
        })
        .map_err(|e| e.to_string())?;
        let info = recording
            .info
            .map_err(|e| format!("{}: {e}", path.display()))?;
        if frames.is_empty() {
            return Err(format!(
                "{} holds no device frames (recorded by {}; the pipeline's recordings have them)",
                path.display(),
                info.source
            ));
        }
        let mut input = RecordedInput {
            scenario_toml: info.scenario_toml,
            ..Default::default()
        };
        for (expected, (index, f)) in frames.into_iter().enumerate() {
            if index != expected as u64 {
                return Err(format!(
                    "{}: the device frame of sample {expected} is missing (the next is {index})",
                    path.display()
                ));
            }
            let start = input.readings.len();
            input.readings.extend_from_slice(f.used());
            input.frames.push(Frame {
                sample_index: index,
                time_s: f.time_s,
                flags: f.flags,
                readings: start..input.readings.len(),
            });
            input
                .truth
                .push(truth.get(&index).copied().unwrap_or_default());
        }
        Ok(input)
    }

    /// Frames in the recording.
    pub fn len(&self) -> usize {
        self.frames.len()
    }

    pub fn is_empty(&self) -> bool {
        self.frames.is_empty()
    }

    /// Fills `out` with frame `index` as it was handed over (header left to the caller);
    /// false past the end.
    pub fn fill_frame(&self, index: usize, out: &mut DeviceFrame) -> bool {
        let Some(f) = self.frames.get(index) else {
            return false;
        };
        let readings = &self.readings[f.readings.clone()];
        out.sample_index = f.sample_index;
        out.time_s = f.time_s;
        out.flags = f.flags;
        out.count = readings.len().min(FRAME_READINGS) as u32;
        out.readings[..readings.len()].copy_from_slice(readings);
        true
    }

    /// The truth recorded for frame `index` (zero if it was not recorded).
    pub fn truth(&self, index: usize) -> TruthMsg {
        self.truth.get(index).copied().unwrap_or_default()
    }
}
