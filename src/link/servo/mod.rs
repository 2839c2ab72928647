//! Serial servo rigs: the mapping from joint angles to servo targets, and the controllers'
//! own byte protocols.
//!
//! [`ServoRig`] is a pure state machine (no I/O, no clock: time is an argument). Per servo,
//! each frame:
//!
//! 1. **Tracking** (the joint's angle is valid): the angle is mapped linearly from
//!    `angle_min..angle_max` to `pulse_min..pulse_max` (swapped when `reversed`),
//!    extrapolated outside, then clamped to `limit_min..=limit_max`.
//! 2. **Holding** (the angle is invalid, for less than `hold_ms`): the target stays where it
//!    was.
//! 3. **Returning** (invalid for `hold_ms` or longer): the target moves to `neutral` at
//!    `neutral_speed` units/s.
//!
//! Every change of the commanded target is bounded by `slew` units/s (returning: by the
//! smaller of `slew` and `neutral_speed`), and every command is clamped to the limits. Before
//! the first valid angle the rig commands `neutral`.
//!
//! Units are the controller's: microseconds of pulse for the Pololu Maestro (the encoder sends
//! quarter-µs) and the SSC-32, position steps for Feetech bus servos (STS3215: 0..4095 over
//! 360°).
//!
//! ```toml
//! [[servo]]
//! joint = "l_elbow_flex"   # one of pose::JOINT_NAMES
//! channel = 0              # Maestro/SSC-32 channel, or Feetech servo ID
//! angle_min = 0.0          # degrees ...
//! angle_max = 150.0
//! pulse_min = 1000         # ... to these units (alias position_min / position_max)
//! pulse_max = 2000
//! reversed = false         # optional, default false
//! limit_min = 1050         # optional hard limits, default the pulse range
//! limit_max = 1950
//! neutral = 1500           # optional, default the middle of the limits
//! slew = 2000.0            # optional, units per second; default unlimited
//! hold_ms = 1000           # optional, default 1000
//! neutral_speed = 200.0    # optional, units per second; default (limit range)/5
//! ```
//!
//! `[[servo]]` tables with no servo output (`serial:PATH:maestro|ssc32|feetech`, in an
//! `[[output]]` table or from `track --out`) are an error at start-up: they would drive
//! nothing.

pub mod feetech;
pub mod maestro;
pub mod ssc32;

use serde::Deserialize;

use crate::pose::{JointAngles, JOINT_NAMES};

/// Most servos one rig drives (the SSC-32 has 32 channels).
pub const MAX_SERVOS: usize = 32;

/// One `[[servo]]` table.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServoConfig {
    /// The joint this servo follows, one of [`JOINT_NAMES`].
    pub joint: String,
    /// Controller channel (Maestro, SSC-32) or bus servo ID (Feetech).
    pub channel: u8,
    pub angle_min: f64,
    pub angle_max: f64,
    #[serde(alias = "position_min")]
    pub pulse_min: u16,
    #[serde(alias = "position_max")]
    pub pulse_max: u16,
    #[serde(default)]
    pub reversed: bool,
    pub limit_min: Option<u16>,
    pub limit_max: Option<u16>,
    pub neutral: Option<u16>,
    /// Units per second; `None` = unlimited.
    pub slew: Option<f64>,
    #[serde(default = "default_hold_ms")]
    pub hold_ms: u32,
    /// Units per second; `None` = the limit range in 5 s.
    pub neutral_speed: Option<f64>,
}

fn default_hold_ms() -> u32 {
    1000
}

/// What a servo is doing this frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ServoState {
    /// Following a valid angle.
    Tracking,
    /// Angle lost; holding the last target until the hold timeout.
    Holding,
    /// Angle lost longer than the hold timeout; moving to (or at) neutral.
    Returning,
}

#[derive(Clone, Copy, Debug)]
struct Servo {
    joint: usize,
    angle_min: f64,
    angle_span: f64,
    pulse_min: f64,
    pulse_span: f64,
    limit_min: f64,
    limit_max: f64,
    neutral: f64,
    slew: f64,
    neutral_speed: f64,
    hold_us: u64,
    pos: f64,
    lost_since: Option<u64>,
    state: ServoState,
}

/// The servo rig's state machine. See the module docs.
#[derive(Clone, Debug)]
pub struct ServoRig {
    servos: heapless::Vec<Servo, MAX_SERVOS>,
    channels: heapless::Vec<u8, MAX_SERVOS>,
    targets: heapless::Vec<u16, MAX_SERVOS>,
    last_us: Option<u64>,
    /// [`ServoRig::park`] was called: skip the hold, angles or not.
    parked: bool,
}

impl ServoConfig {
    /// Checks one table; errors are `field: message`.
    pub fn validate(&self) -> Result<(), String> {
        if !JOINT_NAMES.contains(&self.joint.as_str()) {
            return Err(format!(
                "joint: {:?} is not one of {}",
                self.joint,
                JOINT_NAMES.join(", ")
            ));
        }
        if !(self.angle_min.is_finite() && self.angle_max.is_finite())
            || self.angle_min == self.angle_max
        {
            return Err(format!(
                "angle_max: angle range {}..{} must be two different finite angles",
                self.angle_min, self.angle_max
            ));
        }
        let (lo, hi) = self.limits();
        if lo > hi {
            return Err(format!("limit_max: {hi} is below limit_min {lo}"));
        }
        let n = self.neutral_value();
        if n < lo || n > hi {
            return Err(format!("neutral: {n} is outside the limits {lo}..={hi}"));
        }
        for (name, v) in [("slew", self.slew), ("neutral_speed", self.neutral_speed)] {
            if let Some(v) = v {
                if v.is_nan() || v <= 0.0 {
                    return Err(format!(
                        "{name}: {v} must be a positive number of units per second"
                    ));
                }
            }
        }
        Ok(())
    }

    /// The hard limits, defaulting to the pulse range.
    pub fn limits(&self) -> (u16, u16) {
        (
            self.limit_min.unwrap_or(self.pulse_min.min(self.pulse_max)),
            self.limit_max.unwrap_or(self.pulse_min.max(self.pulse_max)),
        )
    }

    fn neutral_value(&self) -> u16 {
        let (lo, hi) = self.limits();
        self.neutral.unwrap_or(((lo as u32 + hi as u32) / 2) as u16)
    }
}

impl ServoRig {
    /// Builds a rig from `[[servo]]` tables; errors are `servo[i].field: message`.
    pub fn new(config: &[ServoConfig]) -> Result<ServoRig, String> {
        if config.is_empty() {
            return Err("servo: no [[servo]] tables; a servo output needs at least one".into());
        }
        if config.len() > MAX_SERVOS {
            return Err(format!(
                "servo: {} servos configured, at most {MAX_SERVOS} are supported",
                config.len()
            ));
        }
        let mut rig = ServoRig {
            servos: heapless::Vec::new(),
            channels: heapless::Vec::new(),
            targets: heapless::Vec::new(),
            last_us: None,
            parked: false,
        };
        for (i, c) in config.iter().enumerate() {
            c.validate().map_err(|m| format!("servo[{i}].{m}"))?;
            if config[..i].iter().any(|o| o.channel == c.channel) {
                return Err(format!(
                    "servo[{i}].channel: {} is used by an earlier servo",
                    c.channel
                ));
            }
            let (lo, hi) = c.limits();
            let neutral = c.neutral_value() as f64;
            let (pmin, pmax) = if c.reversed {
                (c.pulse_max, c.pulse_min)
            } else {
                (c.pulse_min, c.pulse_max)
            };
            let s = Servo {
                joint: JOINT_NAMES.iter().position(|j| *j == c.joint).unwrap_or(0),
                angle_min: c.angle_min,
                angle_span: c.angle_max - c.angle_min,
                pulse_min: pmin as f64,
                pulse_span: pmax as f64 - pmin as f64,
                limit_min: lo as f64,
                limit_max: hi as f64,
                neutral,
                slew: c.slew.unwrap_or(f64::INFINITY),
                neutral_speed: c.neutral_speed.unwrap_or(((hi - lo) as f64 / 5.0).max(1.0)),
                hold_us: c.hold_ms as u64 * 1000,
                pos: neutral,
                lost_since: None,
                state: ServoState::Returning,
            };
            // capacities equal MAX_SERVOS, checked above
            let _ = rig.servos.push(s);
            let _ = rig.channels.push(c.channel);
            let _ = rig.targets.push(neutral as u16);
        }
        Ok(rig)
    }

    /// Advances to `now_us` with this frame's angles; returns the targets, one per servo in
    /// config order (see [`ServoRig::channels`]).
    pub fn update(&mut self, now_us: u64, angles: &JointAngles) -> &[u16] {
        let dt = match self.last_us {
            Some(t0) if now_us > t0 => (now_us - t0) as f64 * 1e-6,
            _ => 0.0,
        };
        if self.last_us.is_none_or(|t0| now_us > t0) {
            self.last_us = Some(now_us);
        }
        let parked = self.parked;
        for (s, t) in self.servos.iter_mut().zip(self.targets.iter_mut()) {
            let angle = angles
                .0
                .get(s.joint)
                .copied()
                .flatten()
                .filter(|a| a.is_finite() && !parked);
            let (goal, rate) = match angle {
                Some(a) => {
                    s.lost_since = None;
                    s.state = ServoState::Tracking;
                    let u = (a - s.angle_min) / s.angle_span;
                    // A huge angle over a tiny span makes `u` infinite, and times a zero
                    // pulse span that is NaN, which `clamp` passes through: a zero span
                    // maps everything to `pulse_min`, and NaN holds where the servo is.
                    let p = if s.pulse_span == 0.0 {
                        s.pulse_min
                    } else {
                        s.pulse_min + u * s.pulse_span
                    };
                    let p = if p.is_nan() { s.pos } else { p };
                    (p.clamp(s.limit_min, s.limit_max), s.slew)
                }
                None => {
                    let since = *s.lost_since.get_or_insert(now_us);
                    if !parked && now_us.saturating_sub(since) < s.hold_us {
                        s.state = ServoState::Holding;
                        (s.pos, s.slew)
                    } else {
                        s.state = ServoState::Returning;
                        (s.neutral, s.slew.min(s.neutral_speed))
                    }
                }
            };
            let max_step = if rate.is_infinite() {
                f64::INFINITY
            } else {
                rate * dt
            };
            s.pos += (goal - s.pos).clamp(-max_step, max_step);
            s.pos = s.pos.clamp(s.limit_min, s.limit_max);
            *t = s.pos.round() as u16;
        }
        &self.targets
    }

    /// Moves every servo towards `neutral` as if its joint had been lost for longer than
    /// `hold_ms` (at the smaller of `slew` and `neutral_speed`, no hold): the clean-stop
    /// path. Call it repeatedly, with the time, until [`ServoRig::at_neutral`].
    pub fn park(&mut self, now_us: u64) -> &[u16] {
        self.parked = true;
        self.update(now_us, &JointAngles::default())
    }

    /// Whether every servo's target is its neutral.
    pub fn at_neutral(&self) -> bool {
        self.servos
            .iter()
            .zip(&self.targets)
            .all(|(s, &t)| t == s.neutral.round() as u16)
    }

    /// The targets of the last update (neutral before the first).
    pub fn targets(&self) -> &[u16] {
        &self.targets
    }

    /// Channel (or ID) of each servo, in config order.
    pub fn channels(&self) -> &[u8] {
        &self.channels
    }

    /// What servo `i` did in the last update.
    pub fn state(&self, i: usize) -> Option<ServoState> {
        self.servos.get(i).map(|s| s.state)
    }

    /// Number of servos.
    pub fn len(&self) -> usize {
        self.servos.len()
    }

    pub fn is_empty(&self) -> bool {
        self.servos.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A finite but huge angle over a tiny angle range is an infinite `u`; with equal
    /// pulses that made a NaN target, sent as 0 (outside the limits). Found by
    /// tests/proptests.rs.
    #[test]
    fn huge_angles_over_tiny_ranges_stay_within_the_limits() {
        let c: ServoConfig = toml::from_str(
            "joint = \"l_elbow_flex\"\nchannel = 0\nangle_min = 0.0\nangle_max = 1e-300\n\
             pulse_min = 1500\npulse_max = 1500\nlimit_min = 1000\nlimit_max = 2000\n",
        )
        .unwrap();
        let mut rig = ServoRig::new(&[c]).unwrap();
        let mut angles = JointAngles::default();
        angles.0[2] = Some(1e300);
        assert_eq!(rig.update(0, &angles), &[1500]);
        angles.0[2] = Some(-f64::MAX);
        assert_eq!(rig.update(1000, &angles), &[1500]);
        let c: ServoConfig = toml::from_str(
            "joint = \"l_elbow_flex\"\nchannel = 0\nangle_min = 0.0\nangle_max = 1e-300\n\
             pulse_min = 1000\npulse_max = 2000\n",
        )
        .unwrap();
        let mut rig = ServoRig::new(&[c]).unwrap();
        angles.0[2] = Some(f64::MAX);
        assert_eq!(rig.update(0, &angles), &[2000]);
        angles.0[2] = Some(f64::MIN);
        assert_eq!(rig.update(1, &angles), &[1000]);
    }

    #[test]
    fn park_skips_the_hold_and_ramps_to_neutral() {
        let c: ServoConfig = toml::from_str(
            "joint = \"l_elbow_flex\"\nchannel = 0\nangle_min = 0.0\nangle_max = 100.0\n\
             pulse_min = 1000\npulse_max = 2000\nneutral_speed = 500.0\nhold_ms = 60000\n",
        )
        .unwrap();
        let mut rig = ServoRig::new(&[c]).unwrap();
        let mut angles = JointAngles::default();
        angles.0[JOINT_NAMES
            .iter()
            .position(|j| *j == "l_elbow_flex")
            .unwrap()] = Some(100.0);
        assert_eq!(rig.update(0, &angles), &[2000]);
        assert!(!rig.at_neutral());
        // Still valid angles, an hour of hold: parking ignores both, at 500 units/s.
        assert_eq!(rig.park(500_000), &[1750]);
        assert_eq!(rig.state(0), Some(ServoState::Returning));
        assert_eq!(rig.update(1_000_000, &angles), &[1500]);
        assert!(rig.at_neutral());
    }
}
