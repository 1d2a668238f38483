//! The offline run (`dimu simulate`) into an MCAP file with the pipeline's channels: each
//! step's sensor sample, truth, estimate and attitude as the pipeline's messages (so that
//! `dimu replay` reads both alike), joined into the same viewable rows by the [`McapRecorder`].
//!
//! Not recorded offline: device frames and motor commands (the offline run keeps them
//! inside its acquisition and motor loop), and latency (there is no publishing).

use super::{McapRecorder, RecordingInfo};
use crate::error::RecorderError;
use crate::mcap::McapCounts;
use crate::record::Record;
use dimu_core::offline::StepView;
use dimu_runtime::messages::{AttitudeMsg, EstimateMsg, flags};
use dimu_runtime::pipeline::convert::{
    aligned_to_message, attitude_flags, fill_estimate, truth_to_message,
};
use nalgebra::UnitQuaternion;
use std::path::Path;

fn wxyz(q: &UnitQuaternion<f64>) -> [f64; 4] {
    [q.w, q.i, q.j, q.k]
}

/// An offline run's MCAP file.
pub struct OfflineRecorder {
    mcap: McapRecorder,
    estimate: Box<EstimateMsg>,
}

impl OfflineRecorder {
    pub fn create(
        path: impl AsRef<Path>,
        info: &RecordingInfo,
    ) -> Result<OfflineRecorder, RecorderError> {
        Ok(OfflineRecorder {
            mcap: McapRecorder::create(path, info)?,
            estimate: Box::default(),
        })
    }

    /// Records one step (`last`: the run's last sample).
    pub fn record(&mut self, step: &StepView<'_>, last: bool) -> Result<(), RecorderError> {
        let end = if last { flags::END_OF_RUN } else { 0 };
        // Flagged as the pipeline's acquisition flags it.
        let suspect = if step.aligned.usable() {
            0
        } else {
            flags::SUSPECT
        };
        let sample = aligned_to_message(step.aligned, 0, end | suspect);
        let truth = truth_to_message(step.truth, 0, end);
        fill_estimate(&mut self.estimate, step.filter, &sample, step.report);
        // The spare logic's decision, as the pipeline's filter flags it: replay compares
        // every bit of the estimate, flags included.
        self.estimate.flags |= attitude_flags(step.attitude_from, step.imu_a_in);
        let attitude = AttitudeMsg {
            sample_index: sample.sample_index,
            time_s: sample.time_s,
            compensated_wxyz: wxyz(&step.attitude.compensated.attitude()),
            raw_wxyz: wxyz(&step.attitude.raw.attitude()),
            estimate_index: sample.sample_index,
            flags: end,
            ..Default::default()
        };
        self.mcap.record(&Record::from(sample))?;
        self.mcap.record(&Record::from(truth))?;
        self.mcap.record(&Record::from(*self.estimate))?;
        self.mcap.record(&Record::from(attitude))
    }

    pub fn finish(self) -> Result<McapCounts, RecorderError> {
        self.mcap.finish()
    }
}
