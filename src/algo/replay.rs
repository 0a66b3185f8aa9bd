//! The replay buffer, on the training device: a ring of transitions sampled uniformly with
//! replacement by `Backend::gather_rows` (so on the GPU, sampling never leaves the device).
//!
//! Each row holds (s, a, r, terminated, s'). With N parallel envs a step inserts N rows. `s'` is
//! the env's *final* observation (`Step::final_obs`), and `terminated` is 1 only for a true
//! terminal state, so a time-limit truncation still bootstraps from V(s'), never a
//! termination: the Bellman target multiplies by (1 − terminated), and truncated rows carry 0.
//!
//! A buffer may also keep each row's return to go, G_t = r_t + γ·G_{t+1} to the end of its
//! episode, written when the episode ends ([`Replay::with_returns`]): the reference value
//! that calibrates a conservative critic (Cal-QL, Nakamoto et al. 2023). A truncated episode's
//! sum stops at its last row, which only lowers the reference, and rows whose episode is still
//! running hold [`NO_RETURN`].

use crate::backend::{view, Backend, ReplayDraw, RngKey, View};
use crate::checkpoint::Snapshot;
use crate::error::{Error, Result};
use crate::rng;

pub struct Replay<B: Backend> {
    pub capacity: usize,
    pub obs_dim: usize,
    pub act_dim: usize,
    /// Rows written so far (saturates at capacity) and the next row to write.
    pub filled: usize,
    pub cursor: usize,
    pub obs: B::Buffer,
    pub act: B::Buffer,
    pub reward: B::Buffer,
    pub terminated: B::Buffer,
    pub next_obs: B::Buffer,
    /// Counter of the sampling stream: every batch advances it by the batch size.
    pub sample_counter: u32,
    /// Each row's return to go, when the buffer keeps them.
    pub returns: Option<Returns<B>>,
}

/// The return to go of a row whose episode has not ended yet: below every value, so that a
/// floor of it holds nothing back.
pub const NO_RETURN: f32 = -f32::MAX;

/// The returns-to-go column of a [`Replay`] and the episodes still running.
pub struct Returns<B: Backend> {
    pub gamma: f32,
    /// `[capacity]`, in the ring's row order.
    pub column: B::Buffer,
    /// Rows pushed since the buffer was made, overwritten ones included.
    pushed: u64,
    /// Per env, the rows of its running episode: (the row's number in `pushed`, its reward).
    open: Vec<Vec<(u64, f32)>>,
}

/// One sampled minibatch, in device buffers the update reads.
pub struct Batch<B: Backend> {
    pub size: usize,
    pub obs: B::Buffer,
    pub act: B::Buffer,
    pub reward: B::Buffer,
    pub terminated: B::Buffer,
    pub next_obs: B::Buffer,
    /// The rows' returns to go ([`NO_RETURN`] where unknown, or where the buffer keeps none).
    pub ret: B::Buffer,
}

/// One vector step's transitions in device buffers, as [`Replay::push_views`] takes them: s,
/// a, r, whether the step terminated, and s′ (the final observation, before any reset).
pub struct DeviceTransitions<'a, B: Backend> {
    pub obs: View<'a, B::Buffer>,
    pub act: View<'a, B::Buffer>,
    pub reward: View<'a, B::Buffer>,
    pub terminated: View<'a, B::Buffer>,
    pub next_obs: View<'a, B::Buffer>,
}

impl<B: Backend> Batch<B> {
    pub fn new(be: &B, size: usize, obs_dim: usize, act_dim: usize) -> Result<Self> {
        Ok(Batch {
            size,
            obs: be.zeros(size * obs_dim)?,
            act: be.zeros(size * act_dim)?,
            reward: be.zeros(size)?,
            terminated: be.zeros(size)?,
            next_obs: be.zeros(size * obs_dim)?,
            ret: be.upload(&vec![NO_RETURN; size])?,
        })
    }
}

impl<B: Backend> Replay<B> {
    pub fn new(be: &B, capacity: usize, obs_dim: usize, act_dim: usize) -> Result<Self> {
        if capacity == 0 {
            return Err(Error::Config("buffer_size must be at least 1".into()));
        }
        Ok(Replay {
            capacity,
            obs_dim,
            act_dim,
            filled: 0,
            cursor: 0,
            obs: be.zeros(capacity * obs_dim)?,
            act: be.zeros(capacity * act_dim)?,
            reward: be.zeros(capacity)?,
            terminated: be.zeros(capacity)?,
            next_obs: be.zeros(capacity * obs_dim)?,
            sample_counter: 0,
            returns: None,
        })
    }

    /// Keeps each row's return to go with discount `gamma` (see the module's doc).
    pub fn with_returns(mut self, be: &B, gamma: f32) -> Result<Self> {
        if !(0.0..=1.0).contains(&gamma) {
            return Err(Error::Config(format!(
                "the returns' discount must be in [0, 1], got {gamma}"
            )));
        }
        let column = be.upload(&vec![NO_RETURN; self.capacity])?;
        self.returns = Some(Returns { gamma, column, pushed: 0, open: Vec::new() });
        Ok(self)
    }

    /// Notes the vector step just pushed, one row per env with `reward`, and writes the
    /// returns to go of the episodes it `ended` (terminated or truncated). Rows the ring has
    /// overwritten since are skipped.
    pub fn note_returns(&mut self, be: &B, reward: &[f32], ended: &[bool]) -> Result<()> {
        let Some(r) = self.returns.as_mut() else { return Ok(()) };
        let n = reward.len();
        if ended.len() != n {
            return Err(Error::shape(
                "Replay::note_returns",
                format!("{n} rewards, {} ends", ended.len()),
            ));
        }
        if r.open.is_empty() {
            r.open = vec![Vec::new(); n];
        } else if r.open.len() != n {
            return Err(Error::shape(
                "Replay::note_returns",
                format!("a step of {n} envs after steps of {}", r.open.len()),
            ));
        }
        let (first, cap) = (r.pushed, self.capacity as u64);
        r.pushed += n as u64;
        if (r.pushed % cap) as usize != self.cursor {
            return Err(Error::Other(
                "the replay's returns to go are out of step with its rows (a push without its note)"
                    .into(),
            ));
        }
        // The new rows replace older ones, whose returns must not stand for them.
        let (at, m) = ((first % cap) as usize, n.min(self.capacity));
        let k = m.min(self.capacity - at);
        be.write(View::new(&r.column, at, k), &vec![NO_RETURN; k])?;
        if m > k {
            be.write(View::new(&r.column, 0, m - k), &vec![NO_RETURN; m - k])?;
        }
        for e in 0..n {
            r.open[e].push((first + e as u64, reward[e]));
            if !ended[e] {
                continue;
            }
            let mut g = 0.0f32;
            for (row, rew) in std::mem::take(&mut r.open[e]).into_iter().rev() {
                g = rew + r.gamma * g;
                if row + cap >= r.pushed {
                    be.write(View::new(&r.column, (row % cap) as usize, 1), &[g])?;
                }
            }
        }
        Ok(())
    }

    /// Appends `n` transitions (host slices, env-major), wrapping around the ring.
    pub fn push(
        &mut self,
        be: &B,
        obs: &[f32],
        act: &[f32],
        reward: &[f32],
        terminated: &[f32],
        next_obs: &[f32],
    ) -> Result<()> {
        let n = reward.len();
        let (od, ad) = (self.obs_dim, self.act_dim);
        if obs.len() != n * od
            || next_obs.len() != n * od
            || act.len() != n * ad
            || terminated.len() != n
        {
            return Err(Error::shape(
                "Replay::push",
                format!("{n} transitions with inconsistent field sizes"),
            ));
        }
        let mut done = 0;
        while done < n {
            // Past capacity only the newest rows survive; writing in chunks keeps that order.
            let k = (n - done).min(self.capacity - self.cursor);
            let at = self.cursor;
            let rows = done..done + k;
            be.write(View::new(&self.obs, at * od, k * od), &obs[rows.start * od..rows.end * od])?;
            be.write(
                View::new(&self.next_obs, at * od, k * od),
                &next_obs[rows.start * od..rows.end * od],
            )?;
            be.write(View::new(&self.act, at * ad, k * ad), &act[rows.start * ad..rows.end * ad])?;
            be.write(View::new(&self.reward, at, k), &reward[rows.clone()])?;
            be.write(View::new(&self.terminated, at, k), &terminated[rows])?;
            self.cursor = (self.cursor + k) % self.capacity;
            self.filled = (self.filled + k).min(self.capacity);
            done += k;
        }
        Ok(())
    }

    /// The counters, and with `rows` the stored transitions (only the filled part).
    /// Appends `n` transitions that already live on the device (a resident env's step), by
    /// device copies into the ring: nothing passes through the host.
    pub fn push_views(&mut self, be: &B, n: usize, t: DeviceTransitions<B>) -> Result<()> {
        if self.returns.is_some() {
            return Err(Error::Config(
                "returns to go are kept for host envs only, not for envs resident on the device"
                    .into(),
            ));
        }
        let (od, ad) = (self.obs_dim, self.act_dim);
        if t.obs.len != n * od
            || t.next_obs.len != n * od
            || t.act.len != n * ad
            || t.reward.len != n
            || t.terminated.len != n
        {
            return Err(Error::shape(
                "Replay::push_views",
                format!("{n} transitions with inconsistent field sizes"),
            ));
        }
        let mut done = 0;
        while done < n {
            let k = (n - done).min(self.capacity - self.cursor);
            let at = self.cursor;
            let (o, a) = ((done * od, k * od), (done * ad, k * ad));
            be.copy(t.obs.sub(o.0, o.1), View::new(&self.obs, at * od, k * od))?;
            be.copy(t.next_obs.sub(o.0, o.1), View::new(&self.next_obs, at * od, k * od))?;
            be.copy(t.act.sub(a.0, a.1), View::new(&self.act, at * ad, k * ad))?;
            be.copy(t.reward.sub(done, k), View::new(&self.reward, at, k))?;
            be.copy(t.terminated.sub(done, k), View::new(&self.terminated, at, k))?;
            self.cursor = (self.cursor + k) % self.capacity;
            self.filled = (self.filled + k).min(self.capacity);
            done += k;
        }
        Ok(())
    }

    pub fn save(&self, be: &B, snap: &mut Snapshot, rows: bool) -> Result<()> {
        self.save_as(be, snap, "replay", rows)
    }

    /// [`Replay::save`] under the key prefix `name` (a second buffer beside the replay).
    pub fn save_as(&self, be: &B, snap: &mut Snapshot, name: &str, rows: bool) -> Result<()> {
        snap.put_u64s(
            format!("{name}.counters"),
            vec![
                self.capacity as u64,
                self.filled as u64,
                self.cursor as u64,
                self.sample_counter as u64,
            ],
        );
        if rows {
            let (f, od, ad) = (self.filled, self.obs_dim, self.act_dim);
            snap.put_f32(format!("{name}.obs"), be.read(view(&self.obs, f * od))?);
            snap.put_f32(format!("{name}.act"), be.read(view(&self.act, f * ad))?);
            snap.put_f32(format!("{name}.reward"), be.read(view(&self.reward, f))?);
            snap.put_f32(format!("{name}.terminated"), be.read(view(&self.terminated, f))?);
            snap.put_f32(format!("{name}.next_obs"), be.read(view(&self.next_obs, f * od))?);
        }
        if let Some(r) = &self.returns {
            let open = r.open.iter().map(|o| o.len() as u64).collect();
            snap.put_u64s(format!("{name}.returns_open"), open);
            let open_rows = r.open.iter().flatten().map(|o| o.0).collect();
            snap.put_u64s(format!("{name}.returns_open_row"), open_rows);
            let open_rewards = r.open.iter().flatten().map(|o| o.1).collect();
            snap.put_f32(format!("{name}.returns_open_reward"), open_rewards);
            snap.put_u64s(format!("{name}.returns_pushed"), vec![r.pushed]);
            if rows {
                snap.put_f32(format!("{name}.returns"), be.read(view(&r.column, self.filled))?);
            }
        }
        Ok(())
    }

    /// Restores what [`Replay::save`] wrote. Returns false when the checkpoint was written
    /// without its transitions: the buffer then starts empty and refills.
    pub fn load(&mut self, be: &B, snap: &Snapshot) -> Result<bool> {
        self.load_as(be, snap, "replay")
    }

    /// [`Replay::load`] of what [`Replay::save_as`] wrote under `name`.
    pub fn load_as(&mut self, be: &B, snap: &Snapshot, name: &str) -> Result<bool> {
        let c = snap.u64s(&format!("{name}.counters"), 4)?;
        if c[0] as usize != self.capacity {
            return Err(snap.error(format!(
                "its {name} buffer holds {} transitions and this run's holds {}",
                c[0], self.capacity
            )));
        }
        self.sample_counter = c[3] as u32;
        if !snap.contains(&format!("{name}.obs")) {
            self.filled = 0;
            self.cursor = 0;
            if let Some(r) = self.returns.as_mut() {
                // The rows are gone; the running episodes' later rows still sum exactly.
                be.write(view(&r.column, self.capacity), &vec![NO_RETURN; self.capacity])?;
                (r.pushed, r.open) = (0, Vec::new());
            }
            return Ok(false);
        }
        let (f, od, ad) = (c[1] as usize, self.obs_dim, self.act_dim);
        if f > self.capacity || c[2] as usize >= self.capacity.max(1) {
            return Err(snap.error(format!("its {name} counters are out of range")));
        }
        let key = |field: &str| format!("{name}.{field}");
        be.write(view(&self.obs, f * od), snap.f32(&key("obs"), f * od)?)?;
        be.write(view(&self.act, f * ad), snap.f32(&key("act"), f * ad)?)?;
        be.write(view(&self.reward, f), snap.f32(&key("reward"), f)?)?;
        be.write(view(&self.terminated, f), snap.f32(&key("terminated"), f)?)?;
        be.write(view(&self.next_obs, f * od), snap.f32(&key("next_obs"), f * od)?)?;
        if let Some(r) = self.returns.as_mut() {
            if !snap.contains(&key("returns")) {
                return Err(snap.error(format!("its {name} buffer has no returns to go")));
            }
            be.write(view(&r.column, f), snap.f32(&key("returns"), f)?)?;
            r.pushed = snap.u64s(&key("returns_pushed"), 1)?[0];
            let lens = snap.u64s_any(&key("returns_open"))?;
            let total = lens.iter().sum::<u64>() as usize;
            let rows = snap.u64s(&key("returns_open_row"), total)?;
            let rewards = snap.f32(&key("returns_open_reward"), total)?;
            let mut at = 0;
            r.open = lens
                .iter()
                .map(|&k| {
                    let k = k as usize;
                    let o =
                        rows[at..at + k].iter().copied().zip(rewards[at..at + k].iter().copied());
                    at += k;
                    o.collect()
                })
                .collect();
        }
        self.filled = f;
        self.cursor = c[2] as usize;
        Ok(true)
    }

    /// Fills `batch` with uniformly drawn rows; the five fields use one key so they stay aligned.
    pub fn sample(&mut self, be: &B, seed: u64, batch: &mut Batch<B>) -> Result<()> {
        let rows = batch.size;
        self.sample_rows(be, seed, rng::stream::REPLAY, batch, 0..rows)
    }

    /// Fills the rows `at` of `batch` with uniformly drawn transitions from the stream
    /// `stream`: two buffers fill one batch between them, each from a stream of its own.
    pub fn sample_rows(
        &mut self,
        be: &B,
        seed: u64,
        stream: u32,
        batch: &mut Batch<B>,
        at: std::ops::Range<usize>,
    ) -> Result<()> {
        if self.filled == 0 {
            return Err(Error::Other("cannot sample from an empty replay buffer".into()));
        }
        if at.end > batch.size || at.start > at.end {
            return Err(Error::shape(
                "Replay::sample_rows",
                format!("rows {at:?} of a batch of {}", batch.size),
            ));
        }
        let b = at.len();
        if b == 0 {
            return Ok(());
        }
        let key = RngKey { seed, stream, counter: self.sample_counter };
        self.sample_counter = self.sample_counter.wrapping_add(b as u32);
        let f = self.filled;
        let draw = ReplayDraw { key, filled: f, rows: b };
        let (od, ad, r0) = (self.obs_dim, self.act_dim, at.start);
        let rows = |buf, cols: usize| View::new(buf, r0 * cols, b * cols);
        be.gather_rows(draw, od, view(&self.obs, f * od), rows(&batch.obs, od))?;
        be.gather_rows(draw, ad, view(&self.act, f * ad), rows(&batch.act, ad))?;
        be.gather_rows(draw, 1, view(&self.reward, f), rows(&batch.reward, 1))?;
        be.gather_rows(draw, 1, view(&self.terminated, f), rows(&batch.terminated, 1))?;
        be.gather_rows(draw, od, view(&self.next_obs, f * od), rows(&batch.next_obs, od))?;
        // Without returns the batch keeps Batch::new's NO_RETURN: the buffers that fill one
        // batch either all keep returns or none does (OffPolicyLearner::set_prior).
        if let Some(r) = &self.returns {
            be.gather_rows(draw, 1, view(&r.column, f), rows(&batch.ret, 1))?;
        }
        Ok(())
    }
}
