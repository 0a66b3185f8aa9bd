//! Domain randomisation: per-env physical parameters drawn afresh at every reset from the env's
//! own seeded reset stream, so that a policy trained across a range of robots transfers to one
//! particular robot (Tobin et al., "Domain Randomization for Transferring Deep Neural Networks
//! from Simulation to the Real World", 2017; Peng et al., "Sim-to-Real Transfer of Robotic
//! Control with Dynamics Randomization", 2018, which randomises mass, damping, gain, latency and
//! observation noise as here).
//!
//! Which parameters an env honours is documented on the env: pendulum uses mass scale, actuator
//! gain, observation noise and latency; the Rapier robots use all six.

use crate::error::{Error, Result};
use crate::rng::Stream;

/// A closed interval `[min, max]` a parameter is drawn from uniformly. `min == max` fixes it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Range {
    pub min: f32,
    pub max: f32,
}

impl Range {
    pub const fn fixed(value: f32) -> Self {
        Range { min: value, max: value }
    }
    pub const fn new(min: f32, max: f32) -> Self {
        Range { min, max }
    }
    /// Draws one value. A fixed range draws nothing, so that `none` leaves the reset stream (and
    /// so the initial states) exactly as an env without randomisation would see it.
    pub fn sample(&self, rng: &mut Stream) -> f32 {
        if self.min == self.max {
            self.min
        } else {
            rng.uniform(self.min, self.max)
        }
    }
}

/// The ranges of every randomised parameter. Build one from a preset with
/// [`Randomization::preset`] or field by field, then [`validate`](Self::validate) it (the
/// constructors in [`crate::env::make`] do).
#[derive(Clone, Debug, PartialEq)]
pub struct Randomization {
    /// Multiplies every link's mass (and inertia). 1 = nominal.
    pub mass_scale: Range,
    /// Multiplies the robots' contact friction (the model's sliding friction). 1 = nominal.
    pub friction: Range,
    /// Extra viscous joint damping, N·m·s/rad, added to every actuated joint of the robots.
    pub joint_damping: Range,
    /// Multiplies the torque an action produces. 1 = nominal.
    pub actuator_gain: Range,
    /// Standard deviation of Gaussian noise added to every observation component.
    pub obs_noise_std: Range,
    /// The action applied at step t is the one sent at step t - k, k drawn uniformly from
    /// `latency_min..=latency_max`; the first k steps of an episode apply zero action.
    pub latency_min: u32,
    pub latency_max: u32,
    /// The observation ends with the last this many actions sent (clipped to the action box,
    /// newest first, zero before an episode's first step), so that with a latency of up to this
    /// many steps the observation still says which actions are yet to arrive: the usual remedy
    /// for latency (legged_gym, Rudin et al. 2022, observes the last action). Not drawn: every
    /// episode observes the same number. 0 observes none.
    pub obs_last_actions: u32,
}

/// Preset names accepted by [`Randomization::preset`].
pub const PRESETS: &[&str] = &["none", "default", "shifted"];

/// The most steps of latency any preset or user range may ask for (a ring buffer per env), and
/// the most last actions an observation may carry.
pub const MAX_LATENCY: u32 = 8;

/// One env's parameters for one episode.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    pub mass_scale: f32,
    pub friction: f32,
    pub joint_damping: f32,
    pub actuator_gain: f32,
    pub obs_noise_std: f32,
    pub latency: u32,
}

impl Sample {
    /// The nominal robot.
    pub const NOMINAL: Sample = Sample {
        mass_scale: 1.0,
        friction: 1.0,
        joint_damping: 0.0,
        actuator_gain: 1.0,
        obs_noise_std: 0.0,
        latency: 0,
    };
}

impl Default for Randomization {
    fn default() -> Self {
        Randomization::none()
    }
}

impl Randomization {
    /// The nominal robot, every episode.
    pub fn none() -> Self {
        Randomization {
            mass_scale: Range::fixed(1.0),
            friction: Range::fixed(1.0),
            joint_damping: Range::fixed(0.0),
            actuator_gain: Range::fixed(1.0),
            obs_noise_std: Range::fixed(0.0),
            latency_min: 0,
            latency_max: 0,
            obs_last_actions: 0,
        }
    }

    /// Training ranges wide enough to cover `shifted`: ±30 % mass, ±25 % gain, friction 0.6–1.2,
    /// up to 0.5 N·m·s/rad extra damping, up to 0.02 observation noise and 0–1 step latency.
    pub fn default_ranges() -> Self {
        Randomization {
            mass_scale: Range::new(0.7, 1.3),
            friction: Range::new(0.6, 1.2),
            joint_damping: Range::new(0.0, 0.5),
            actuator_gain: Range::new(0.75, 1.25),
            obs_noise_std: Range::new(0.0, 0.02),
            latency_min: 0,
            latency_max: 1,
            obs_last_actions: 0,
        }
    }

    /// "The real robot": one fixed robot outside the nominal one, for sim-to-real evaluation. It
    /// is 25 % heavier, has 20 % less actuator gain, more damping and less grip, 0.01
    /// observation noise and one step of latency. On pendulum the gravity term 3g/(2l)·sin θ does
    /// not depend on the mass, while the torque term 3/(m l²)·u shrinks from 3 to
    /// 3·0.8/1.25 = 1.92 per N·m: the swing-up needs more pumping and the delayed, noisy
    /// feedback makes balancing harder, but holding the pole upright needs only a small torque,
    /// so the task stays solvable.
    pub fn shifted() -> Self {
        Randomization {
            mass_scale: Range::fixed(1.25),
            friction: Range::fixed(0.7),
            joint_damping: Range::fixed(0.3),
            actuator_gain: Range::fixed(0.8),
            obs_noise_std: Range::fixed(0.01),
            latency_min: 1,
            latency_max: 1,
            obs_last_actions: 0,
        }
    }

    /// A preset by name: one of [`PRESETS`].
    pub fn preset(name: &str) -> Result<Self> {
        match name {
            "none" => Ok(Self::none()),
            "default" => Ok(Self::default_ranges()),
            "shifted" => Ok(Self::shifted()),
            _ => Err(Error::Config(format!(
                "unknown randomisation preset `{name}`; known presets: {}",
                PRESETS.join(", ")
            ))),
        }
    }

    /// Checks every range: finite, `min <= max`, physically meaningful, latency at most
    /// [`MAX_LATENCY`].
    pub fn validate(&self) -> Result<()> {
        let ranges = [
            ("mass_scale", self.mass_scale, f32::MIN_POSITIVE),
            ("friction", self.friction, 0.0),
            ("joint_damping", self.joint_damping, 0.0),
            ("actuator_gain", self.actuator_gain, 0.0),
            ("obs_noise_std", self.obs_noise_std, 0.0),
        ];
        for (name, r, lowest) in ranges {
            if !(r.min.is_finite() && r.max.is_finite()) {
                return Err(Error::Config(format!("randomisation range {name} is not finite")));
            }
            if r.min > r.max {
                return Err(Error::Config(format!(
                    "randomisation range {name}: min {} > max {}",
                    r.min, r.max
                )));
            }
            if r.min < lowest {
                return Err(Error::Config(format!(
                    "randomisation range {name}: min {} is below {lowest}",
                    r.min
                )));
            }
        }
        if self.latency_min > self.latency_max {
            return Err(Error::Config(format!(
                "randomisation latency: min {} > max {}",
                self.latency_min, self.latency_max
            )));
        }
        if self.latency_max > MAX_LATENCY {
            return Err(Error::Config(format!(
                "randomisation latency: max {} exceeds the supported {MAX_LATENCY} steps",
                self.latency_max
            )));
        }
        if self.obs_last_actions > MAX_LATENCY {
            return Err(Error::Config(format!(
                "observed last actions: {} exceeds the supported {MAX_LATENCY}",
                self.obs_last_actions
            )));
        }
        Ok(())
    }

    /// These ranges with the observed last actions of `other`: a preset that stands for the
    /// same robot seen by the same policy (the fine-tune's target, an evaluation's preset).
    pub fn observing_as(mut self, other: &Randomization) -> Self {
        self.obs_last_actions = other.obs_last_actions;
        self
    }

    /// Whether any parameter varies or differs from nominal.
    pub fn is_none(&self) -> bool {
        *self == Self::none()
    }

    /// Draws one episode's parameters, in a fixed order, from `rng`.
    pub fn sample(&self, rng: &mut Stream) -> Sample {
        let latency = if self.latency_min == self.latency_max {
            self.latency_min
        } else {
            self.latency_min + rng.below(self.latency_max - self.latency_min + 1)
        };
        Sample {
            mass_scale: self.mass_scale.sample(rng),
            friction: self.friction.sample(rng),
            joint_damping: self.joint_damping.sample(rng),
            actuator_gain: self.actuator_gain.sample(rng),
            obs_noise_std: self.obs_noise_std.sample(rng),
            latency,
        }
    }
}

/// A per-env delay line of `latency` actions, each `act_dim` long. Latency 0 passes actions
/// straight through.
#[derive(Clone, Debug)]
pub struct DelayLine {
    pub(crate) buffer: Vec<f32>,
    act_dim: usize,
    pub(crate) latency: usize,
    pub(crate) head: usize,
}

impl DelayLine {
    pub fn new(act_dim: usize) -> Self {
        DelayLine { buffer: Vec::new(), act_dim, latency: 0, head: 0 }
    }

    /// Empties the line and sets its length; the next `latency` outputs are zero actions.
    pub fn reset(&mut self, latency: u32) {
        self.latency = latency as usize;
        self.head = 0;
        self.buffer.clear();
        self.buffer.resize(self.latency * self.act_dim, 0.0);
    }

    /// Pushes `action` and replaces it in place with the action to apply now.
    #[inline]
    pub fn push(&mut self, action: &mut [f32]) {
        if self.latency == 0 {
            return;
        }
        let slot = &mut self.buffer[self.head * self.act_dim..(self.head + 1) * self.act_dim];
        slot.swap_with_slice(action);
        self.head = (self.head + 1) % self.latency;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::stream;

    #[test]
    fn presets_validate_and_unknown_is_config_error() {
        for name in PRESETS {
            Randomization::preset(name).unwrap().validate().unwrap();
        }
        assert!(matches!(Randomization::preset("real"), Err(Error::Config(_))));
    }

    #[test]
    fn inverted_range_is_config_error() {
        let mut r = Randomization::default_ranges();
        r.mass_scale = Range::new(1.2, 0.8);
        let err = r.validate().unwrap_err();
        assert!(matches!(err, Error::Config(ref m) if m.contains("mass_scale")), "{err}");
        let mut r = Randomization::none();
        r.latency_min = 2;
        r.latency_max = 1;
        assert!(matches!(r.validate(), Err(Error::Config(_))));
    }

    #[test]
    fn samples_stay_in_range_and_none_draws_nothing() {
        let r = Randomization::default_ranges();
        let mut rng = Stream::new(1, stream::ENV_RESET);
        for _ in 0..1000 {
            let s = r.sample(&mut rng);
            assert!((0.7..=1.3).contains(&s.mass_scale));
            assert!(s.latency <= 1);
        }
        let mut rng = Stream::new(1, stream::ENV_RESET);
        assert_eq!(Randomization::none().sample(&mut rng), Sample::NOMINAL);
        assert_eq!(rng.counter, 0);
    }

    #[test]
    fn delay_line_delays_by_latency() {
        let mut d = DelayLine::new(1);
        d.reset(2);
        let outs: Vec<f32> = (1..=5)
            .map(|i| {
                let mut a = [i as f32];
                d.push(&mut a);
                a[0]
            })
            .collect();
        assert_eq!(outs, [0.0, 0.0, 1.0, 2.0, 3.0]);
    }
}
