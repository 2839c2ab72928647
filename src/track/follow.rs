//! Colour following: each marker's reference colour follows slow changes of its colour
//! in this camera (a lamp warming up, a webcam's white balance or exposure wandering),
//! bounded, and only from views known to be the marker. Off by default
//! (`color_follow_sigmas = 0`).
//!
//! The set colour (configured, or given to `set_color`) is what the user picked in one
//! light. Each frame the tracker averages the ball's disk (every pixel wholly inside its
//! radius, in the pass that measures the radius, see `filter::refine`). On trusted
//! frames that average is smoothed with a time constant of `color_follow_frames`, and
//! the reference becomes
//!
//! ```text
//! reference = set + (smoothed mean − first mean)       (per Y, Cb, Cr, Q8 DN)
//! ```
//!
//! where the first mean is the first trusted frame's: only the *change* of the ball's
//! colour is followed, never the constant difference between a disk's mean and the set
//! colour (a median of the ball's pixels, its highlight and shaded side weighed
//! differently), which would shift the centre's membership toward the lit side. The
//! reference stays within `color_follow_sigmas`·σ of the set colour in the tracker's
//! colour distance ([`crate::color`]): a step that would leave the bound stops at it.
//!
//! **Trusted** means all of: the marker's own region was found (a centre, not the disk
//! fit in front of a larger region of its colour, a ring around it mostly free of its
//! colour), three quarters of its disk of its colour, and the caller confirmed the view
//! ([`super::CameraTracker::follow_colors`]: the pipeline confirms it when the association
//! reported the marker `tracked`, both views one point that fits the body) for
//! [`CONFIRMED_FRAMES`] frames in a row. A filter on a distractor of the marker's colour is
//! not confirmed, so it never teaches itself the distractor's colour. An unconfirmed view
//! (lost, rejected, hidden) holds the reference, for `color_follow_frames` frames at most:
//! then it is reset to the set colour, and the next trusted frame is a new first mean.
//! A short loss keeps what was learnt, so the marker is found again in its changed colour.
//!
//! The region table's reach plane ([`crate::color::RegionTable::lookup_reach`]) is the
//! set colour's region widened by `color_follow_sigmas`·σ: the particles and the centre's
//! window use it as their fast first test (the exact test is the followed model's), and a
//! group with a member away from its set colour is scanned in it for recovery. Starts
//! scan the set colour's region.
//!
//! Same-colour markers follow each their own reference: they are in different places, in
//! different light (one hand by the lamp, the other in the shade), and one marker's wrong
//! sample cannot move the other's. Their group (the region table, the same-colour
//! restriction) is the set colour's.
//!
//! Integer arithmetic only (Q8 YCbCr, the colour distance), so a run is the same on every
//! CPU; no allocation. Cost: three additions per disk pixel of each ball, and an HSV
//! conversion per step of the bisection per confirmed marker per frame.

use crate::color::{features, ColorModel, Features};

use super::params::MarkerParams;

/// A view is learnt from only after it was confirmed this many frames in a row (the
/// association needs a couple of frames to reject views that disagree).
pub const CONFIRMED_FRAMES: u16 = 3;

/// The colour sample of one frame: sums of the disk's pixels' Y, Cb, Cr and their count.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(super) struct Sample {
    pub sum: [u32; 3],
    pub n: u32,
}

/// One marker's followed reference colour in one camera.
#[derive(Clone, Copy, Debug)]
pub(super) struct Follow {
    /// The set colour's features (the bound is measured from them).
    set: Features,
    /// The set colour, Y Cb Cr in Q8 DN.
    set_q8: [i32; 3],
    /// The followed reference, Y Cb Cr in Q8 DN (`set_q8` when not following).
    at_q8: [i32; 3],
    /// `(color_follow_sigmas · σ)²`; 0 turns following off.
    bound_d2: u32,
    /// The time constant, frames.
    frames: i32,
    /// This frame's sample, if the tracker trusted the marker's region.
    pub sample: Sample,
    /// The mean colour of the first trusted sample since the last reset (Q8 DN): the
    /// ball as it looked when the set colour was right.
    first_q8: Option<[i32; 3]>,
    /// The trusted samples' mean colour, averaged with the time constant (Q8 DN).
    mean_q8: [i32; 3],
    /// Frames in a row the caller confirmed this view.
    confirmed: u16,
    /// Frames since the caller last confirmed it.
    unconfirmed: u32,
}

impl Follow {
    /// Following of `model`'s reference (its set colour) with `p`'s bound and speed.
    pub fn new(model: &ColorModel, p: &MarkerParams) -> Follow {
        let set = model.reference();
        let set_q8 = [set.y, set.cb, set.cr].map(|v| i32::from(v) << 8);
        Follow {
            set,
            set_q8,
            at_q8: set_q8,
            bound_d2: model.d2_within_sigmas(p.color_follow_sigmas),
            frames: p.color_follow_frames.max(1) as i32,
            sample: Sample::default(),
            first_q8: None,
            mean_q8: set_q8,
            confirmed: 0,
            unconfirmed: 0,
        }
    }

    /// Adds a pixel of the ball to this frame's sample.
    #[inline]
    pub fn observe(&mut self, px: [u8; 3]) {
        let s = &mut self.sample;
        for (sum, &v) in s.sum.iter_mut().zip(&px) {
            *sum += u32::from(v);
        }
        s.n += 1;
    }

    /// Whether following is on (the tracker samples only then).
    #[inline]
    pub fn enabled(&self) -> bool {
        self.bound_d2 > 0
    }

    /// Back to the set colour, forgetting what was seen.
    pub fn reset(&mut self, model: &mut ColorModel) {
        self.at_q8 = self.set_q8;
        self.sample = Sample::default();
        self.first_q8 = None;
        self.confirmed = 0;
        self.unconfirmed = 0;
        model.set_reference(self.set);
    }

    /// The followed reference as Y Cb Cr.
    pub fn ycbcr(&self) -> [u8; 3] {
        self.at_q8.map(round_dn)
    }

    /// The caller's verdict on this frame's view. A confirmed view's sample (once
    /// confirmed [`CONFIRMED_FRAMES`] in a row) updates the averaged mean, and the
    /// reference moves to the set colour plus the mean's change since the first sample,
    /// within the bound. An unconfirmed view holds the reference, for at most the time
    /// constant: after that many unconfirmed frames it is reset. The sample is used up.
    pub fn confirm(&mut self, confirmed: bool, model: &mut ColorModel) {
        let sample = std::mem::take(&mut self.sample);
        if !confirmed {
            self.confirmed = 0;
            self.unconfirmed = self.unconfirmed.saturating_add(1);
            if self.unconfirmed >= self.frames as u32 && self.first_q8.is_some() {
                self.reset(model);
            }
            return;
        }
        self.unconfirmed = 0;
        self.confirmed = self.confirmed.saturating_add(1);
        if self.confirmed < CONFIRMED_FRAMES || sample.n == 0 || !self.enabled() {
            return;
        }
        let n = u64::from(sample.n);
        // The sample's mean in Q8, rounded.
        let mean: [i32; 3] =
            std::array::from_fn(|c| ((u64::from(sample.sum[c]) * 256 + n / 2) / n) as i32);
        let Some(first) = self.first_q8 else {
            self.first_q8 = Some(mean);
            self.mean_q8 = mean;
            return;
        };
        let mut target = self.set_q8;
        for c in 0..3 {
            // Truncates toward zero: the same on every CPU.
            self.mean_q8[c] += (mean[c] - self.mean_q8[c]) / self.frames;
            target[c] += self.mean_q8[c] - first[c];
        }
        if let Some(at) = self.bounded(target, model) {
            self.at_q8 = at;
            model.set_reference(features(self.ycbcr()));
        }
    }

    /// The longest part of the step from the reference to `to` that ends within the
    /// bound (found by bisection, to 1/32 of the step; `None` if not even that is).
    fn bounded(&self, to: [i32; 3], model: &ColorModel) -> Option<[i32; 3]> {
        let inside = |t: i32| {
            let at: [i32; 3] =
                std::array::from_fn(|c| self.at_q8[c] + (to[c] - self.at_q8[c]) * t / 32);
            let d2 = model.distance2_between(&self.set, &features(at.map(round_dn)));
            (d2 <= self.bound_d2).then_some(at)
        };
        if let Some(at) = inside(32) {
            return Some(at);
        }
        let (mut lo, mut hi, mut best) = (0, 32, None);
        while hi - lo > 1 {
            let mid = (lo + hi) / 2;
            match inside(mid) {
                Some(at) => (lo, best) = (mid, Some(at)),
                None => hi = mid,
            }
        }
        best
    }

    /// Whether the reference is the set colour.
    pub fn at_set(&self) -> bool {
        self.at_q8 == self.set_q8
    }
}

/// A Q8 DN value as the nearest whole DN, 0..=255.
#[inline]
fn round_dn(q8: i32) -> u8 {
    ((q8 + 128) >> 8).clamp(0, 255) as u8
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::color::rgb_to_ycbcr;

    /// Following on, bound 1 σ.
    fn params() -> MarkerParams {
        MarkerParams {
            color_follow_sigmas: 1.0,
            ..MarkerParams::default()
        }
    }

    fn follow(rgb: [u8; 3]) -> (Follow, ColorModel) {
        let p = params();
        let model = p.color_model(rgb);
        (Follow::new(&model, &p), model)
    }

    /// `f`'s sample of `n` pixels of `rgb`.
    fn observe(f: &mut Follow, rgb: [u8; 3], n: u32) {
        for _ in 0..n {
            f.observe(rgb_to_ycbcr(rgb));
        }
    }

    fn ycc(rgb: [u8; 3]) -> Features {
        features(rgb_to_ycbcr(rgb))
    }

    #[test]
    fn follows_the_change_slowly_and_within_the_bound() {
        let blue = [40, 80, 220];
        // The ball's disk looks a little different from the set colour (its highlight,
        // the shading): that offset is no drift and is not followed.
        let seen = [44, 84, 216];
        // Then the light warms, moving it well over the bound away.
        let warm = [40, 170, 200];
        let (mut f, mut m) = follow(blue);
        let bound = m.d2_within_sigmas(params().color_follow_sigmas);
        for _ in 0..60 {
            observe(&mut f, seen, 40);
            f.confirm(true, &mut m);
            assert!(m.distance2(&ycc(blue)) < bound / 50, "{:?}", m.reference());
        }
        let drift = m.distance2_between(&ycc(seen), &ycc(warm));
        assert!(drift > bound * 2, "{drift} {bound}");
        let mut last = 0;
        for k in 0..300 {
            observe(&mut f, warm, 40);
            f.confirm(true, &mut m);
            // Away from the set colour (but for the rounding to whole DN), never beyond
            // the bound.
            let from_set = m.distance2(&ycc(blue));
            assert!(from_set * 21 >= last * 20, "frame {k}: {from_set} < {last}");
            assert!(from_set <= bound, "frame {k}: {from_set} > {bound}");
            if k == 0 {
                // Slow: a thirtieth of the way to the new colour in the first frame.
                assert!(from_set * 25 < bound, "{from_set} {bound}");
            }
            last = from_set;
        }
        // As near the warm colour as the bound lets it.
        assert!(last * 10 > bound * 8, "{last} {bound}");
        assert!(m.distance2(&ycc(warm)) < m.distance2_between(&ycc(blue), &ycc(warm)));
        // Reset: back to the set colour at once.
        f.reset(&mut m);
        assert!(f.at_set());
        assert_eq!(m.reference(), ycc(blue));
    }

    #[test]
    fn learns_only_from_views_confirmed_several_frames_in_a_row_and_forgets_when_lost() {
        let red = [210, 40, 60];
        let off = [220, 40, 90];
        let (mut f, mut m) = follow(red);
        for k in 0..20 {
            // Confirmed every other frame: never CONFIRMED_FRAMES in a row.
            observe(&mut f, if k < 10 { red } else { off }, 30);
            f.confirm(k % 2 == 0, &mut m);
            assert!(f.at_set() && f.first_q8.is_none(), "frame {k}");
        }
        for _ in 0..CONFIRMED_FRAMES {
            observe(&mut f, red, 30);
            f.confirm(true, &mut m);
        }
        assert!(f.first_q8.is_some() && f.at_set());
        observe(&mut f, off, 30);
        f.confirm(true, &mut m);
        assert!(!f.at_set());
        // No sample, no step.
        let before = f.ycbcr();
        f.confirm(true, &mut m);
        assert_eq!(f.ycbcr(), before);
        // Unconfirmed (rejected, lost): held for the time constant, then reset.
        let frames = params().color_follow_frames;
        for _ in 0..frames - 1 {
            observe(&mut f, off, 30);
            f.confirm(false, &mut m);
            assert_eq!(f.ycbcr(), before);
        }
        f.confirm(false, &mut m);
        assert!(f.at_set() && f.first_q8.is_none());
        assert_eq!(m.reference(), ycc(red));
    }

    #[test]
    fn off_when_the_bound_is_zero() {
        let p = MarkerParams {
            color_follow_sigmas: 0.0,
            ..MarkerParams::default()
        };
        let m0 = p.color_model([210, 40, 60]);
        let mut m = m0.clone();
        let mut f = Follow::new(&m, &p);
        assert!(!f.enabled());
        for k in 0..50 {
            observe(
                &mut f,
                if k < 10 { [210, 40, 60] } else { [230, 40, 90] },
                30,
            );
            f.confirm(true, &mut m);
        }
        assert!(f.at_set());
        assert_eq!(m.reference(), m0.reference());
    }
}
