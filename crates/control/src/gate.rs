//! The tracker gate: may this tick act on the latest tracked frame, or must it hold?
//!
//! An agent must never act on an old or broken picture of where its devices are. The gate
//! reads each frame's capture time, sequence number and validity, and the tick's time, and
//! answers `Act` or `Hold(reason)`. Holding is not a fault: the devices stop and wait, and the
//! loop acts again on the first good frame. A restarted tracker (new publisher, or its
//! sequence jumping back) also holds until `settle_frames` consecutive good frames have come,
//! so a camera that restarts mid-move is not trusted on its first, possibly half-exposed,
//! frame; the TSM relocalises from those frames.
//!
//! Pure: time is an argument (ns on the tracker's clock, CLOCK_REALTIME in the study set-up).

/// What the gate is told about the newest frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameInfo {
    /// Capture time, ns.
    pub capture_time_ns: u64,
    /// Producer's frame counter.
    pub sequence: u64,
    /// All three guidewire points valid (the observation needs the three).
    pub valid: bool,
    /// First frame of a new publisher (tracker-ipc's `Received::new_publisher`).
    pub new_publisher: bool,
}

/// Why a tick holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum HoldReason {
    /// No frame yet.
    NoFrame,
    /// The newest frame is older than the limit.
    Stale {
        /// Age of the newest frame, ns.
        age_ns: u64,
    },
    /// The newest frame lacks valid guidewire points.
    Invalid,
    /// The tracker restarted; waiting for this many more good frames.
    Settling {
        /// Good frames still needed.
        remaining: u32,
    },
    /// The frame's time stamp lies in the future of the tick (clock trouble).
    FromTheFuture,
}

/// The gate's answer for one tick.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Gate {
    /// The frame is fresh and valid: act on it.
    Act,
    /// Hold the devices.
    Hold(HoldReason),
}

/// Tolerated clock skew between the tracker's stamps and the loop's clock, ns.
const FUTURE_TOLERANCE_NS: u64 = 5_000_000;

/// The tracker gate.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackerGate {
    stale_after_ns: u64,
    settle_frames: u32,
    newest: Option<FrameInfo>,
    settling: u32,
    restarts: u64,
}

impl TrackerGate {
    /// A gate holding on frames older than `stale_after_ns` (200 ms in issue 14) and for
    /// `settle_frames` good frames after a tracker restart.
    pub fn new(stale_after_ns: u64, settle_frames: u32) -> Self {
        Self {
            stale_after_ns,
            settle_frames,
            newest: None,
            settling: 0,
            restarts: 0,
        }
    }

    /// Tracker restarts seen so far.
    pub fn restarts(&self) -> u64 {
        self.restarts
    }

    /// Records a frame as it arrives. A frame not newer than the newest one (reordered or
    /// repeated delivery) is ignored; a newer one from a new publisher, or whose sequence went
    /// back, is a tracker restart.
    pub fn frame(&mut self, f: FrameInfo) {
        if let Some(prev) = self.newest {
            if f.capture_time_ns <= prev.capture_time_ns {
                return;
            }
            if f.new_publisher || f.sequence < prev.sequence {
                self.restarts += 1;
                self.settling = self.settle_frames;
            }
        }
        // Only good frames count towards settling.
        if f.valid && self.settling > 0 {
            self.settling -= 1;
        }
        self.newest = Some(f);
    }

    /// The answer for a tick at `now_ns`.
    pub fn check(&self, now_ns: u64) -> Gate {
        let Some(f) = self.newest else {
            return Gate::Hold(HoldReason::NoFrame);
        };
        if f.capture_time_ns > now_ns.saturating_add(FUTURE_TOLERANCE_NS) {
            return Gate::Hold(HoldReason::FromTheFuture);
        }
        let age_ns = now_ns.saturating_sub(f.capture_time_ns);
        if age_ns > self.stale_after_ns {
            return Gate::Hold(HoldReason::Stale { age_ns });
        }
        if !f.valid {
            return Gate::Hold(HoldReason::Invalid);
        }
        if self.settling > 0 {
            return Gate::Hold(HoldReason::Settling {
                remaining: self.settling,
            });
        }
        Gate::Act
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;
    /// 7.5 Hz.
    const PERIOD: u64 = 133 * MS + MS / 3;

    fn frame(seq: u64, t: u64) -> FrameInfo {
        FrameInfo {
            capture_time_ns: t,
            sequence: seq,
            valid: true,
            new_publisher: seq == 0,
        }
    }

    #[test]
    fn fresh_valid_frames_act_and_a_silent_tracker_holds_after_200_ms() {
        let mut g = TrackerGate::new(200 * MS, 2);
        assert_eq!(g.check(0), Gate::Hold(HoldReason::NoFrame));
        let t0 = 1_000 * MS;
        let mut first = frame(0, t0);
        first.new_publisher = true;
        g.frame(first);
        assert_eq!(
            g.check(t0 + 10 * MS),
            Gate::Act,
            "the very first publisher is not a restart"
        );
        for k in 1..5 {
            g.frame(frame(k, t0 + k * PERIOD));
            assert_eq!(g.check(t0 + k * PERIOD + 20 * MS), Gate::Act);
        }
        let last = t0 + 4 * PERIOD;
        assert_eq!(
            g.check(last + 200 * MS),
            Gate::Act,
            "exactly 200 ms: still fresh"
        );
        assert_eq!(
            g.check(last + 200 * MS + 1),
            Gate::Hold(HoldReason::Stale {
                age_ns: 200 * MS + 1
            })
        );
        // The next frame resumes at once.
        g.frame(frame(5, last + 300 * MS));
        assert_eq!(g.check(last + 301 * MS), Gate::Act);
    }

    #[test]
    fn invalid_frames_hold_and_do_not_refresh_the_picture() {
        let mut g = TrackerGate::new(200 * MS, 2);
        g.frame(frame(0, 0));
        let mut bad = frame(1, PERIOD);
        bad.valid = false;
        g.frame(bad);
        assert_eq!(g.check(PERIOD + MS), Gate::Hold(HoldReason::Invalid));
        g.frame(frame(2, 2 * PERIOD));
        assert_eq!(g.check(2 * PERIOD + MS), Gate::Act);
    }

    #[test]
    fn a_restarted_tracker_holds_until_it_has_settled() {
        let mut g = TrackerGate::new(200 * MS, 2);
        g.frame(frame(0, 0));
        g.frame(frame(1, PERIOD));
        // Restart: sequence back to 0 from a new publisher, two good frames needed.
        let t = 2 * PERIOD;
        g.frame(frame(0, t));
        assert_eq!(g.restarts(), 1);
        assert_eq!(
            g.check(t + MS),
            Gate::Hold(HoldReason::Settling { remaining: 1 })
        );
        let mut bad = frame(1, t + PERIOD);
        bad.valid = false;
        g.frame(bad);
        assert_eq!(g.check(t + PERIOD + MS), Gate::Hold(HoldReason::Invalid));
        g.frame(frame(2, t + 2 * PERIOD));
        assert_eq!(g.check(t + 2 * PERIOD + MS), Gate::Act);
        // A sequence that jumps back without a new publisher is a restart too.
        let mut back = frame(1, t + 3 * PERIOD);
        back.new_publisher = false;
        g.frame(back);
        assert_eq!(g.restarts(), 2);
        assert!(matches!(
            g.check(t + 3 * PERIOD + MS),
            Gate::Hold(HoldReason::Settling { .. })
        ));
    }

    #[test]
    fn reordered_and_future_frames() {
        let mut g = TrackerGate::new(200 * MS, 2);
        g.frame(frame(0, 10 * PERIOD));
        g.frame(frame(2, 12 * PERIOD));
        // Frame 1 arrives late: ignored, the newest stays frame 2.
        let mut late = frame(1, 11 * PERIOD);
        late.valid = false;
        g.frame(late);
        assert_eq!(g.check(12 * PERIOD + MS), Gate::Act);
        assert_eq!(g.restarts(), 0);
        // A stamp 1 s ahead of the loop's clock.
        g.frame(frame(3, 20 * PERIOD));
        assert_eq!(g.check(12 * PERIOD), Gate::Hold(HoldReason::FromTheFuture));
    }
}
