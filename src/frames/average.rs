//! Averaging live frames into one still image: a floor image for the floor
//! calibration with the sensor's noise averaged out.

use opencv::core::{self, Mat};
use opencv::prelude::*;

use super::{FrameError, FrameSource};

impl FrameSource {
    /// The mean of the next `n` frames (8-bit, as decoded); fewer when the
    /// source ends first, an error when it gives none.
    pub fn average(&mut self, n: usize) -> Result<(Mat, usize), FrameError> {
        let mut sum = Mat::default();
        let mut count = 0usize;
        while count < n {
            let Some(frame) = self.next_frame()? else { break };
            let mut f = Mat::default();
            frame.image.convert_to(&mut f, core::CV_64F, 1.0, 0.0)?;
            if count == 0 {
                sum = f;
            } else if f.size()? != sum.size()? || f.typ() != sum.typ() {
                return Err(FrameError::Produce {
                    source_desc: self.describe().to_string(),
                    reason: "the frame size changed while averaging".into(),
                });
            } else {
                let mut next = Mat::default();
                core::add(&sum, &f, &mut next, &core::no_array(), -1)?;
                sum = next;
            }
            count += 1;
        }
        if count == 0 {
            return Err(FrameError::Produce {
                source_desc: self.describe().to_string(),
                reason: "no frame to average".into(),
            });
        }
        let mut mean = Mat::default();
        sum.convert_to(&mut mean, core::CV_8U, 1.0 / count as f64, 0.0)?;
        Ok((mean, count))
    }
}
