//! Uniform experience replay over team transitions, in flat f32 rows.
//!
//! One transition is one env step of the whole team: every agent's observation, action and
//! reward, the next observations, whether the episode *terminated* (a time-limit truncation is
//! not a termination: the target bootstraps through it), and the scenario id (MAUPG samples
//! all scenarios from one buffer). Storage grows as it fills, up to the capacity, then the
//! oldest transition is overwritten.

use rand::{Rng, SeedableRng};
use tch::Tensor;

/// One team transition, borrowed from the producer's buffers.
pub struct Transition<'a> {
    /// `[agents][obs_dim]`.
    pub obs: &'a [f32],
    /// `[agents][act_dim]`.
    pub act: &'a [f32],
    /// `[agents]`.
    pub rew: &'a [f32],
    /// `[agents]`: the individual part of `rew`, in a replay [`Replay::with_individual`]
    /// (empty otherwise).
    pub ind: &'a [f32],
    /// `[agents][act_dim]`: QLB's action in this state, in a replay [`Replay::with_teacher`]
    /// (empty otherwise).
    pub teach: &'a [f32],
    /// `[agents][obs_dim]`.
    pub next_obs: &'a [f32],
    /// The episode ended in a terminal state (not by the time limit).
    pub terminal: bool,
    /// Scenario id.
    pub scenario: u8,
}

/// A sampled minibatch as tensors, `[batch, agents, ...]`.
pub struct Batch {
    /// `[B, A, D]`.
    pub obs: Tensor,
    /// `[B, A, 9]`.
    pub act: Tensor,
    /// `[B, A]`.
    pub rew: Tensor,
    /// `[B, A]`: the individual part of `rew`, from a replay that keeps it.
    pub ind: Option<Tensor>,
    /// `[B, A, 9]`: QLB's actions in these states, from a replay that keeps them.
    pub teach: Option<Tensor>,
    /// `[B, A, D]`.
    pub next_obs: Tensor,
    /// `[B]`: 1.0 where the next state is terminal.
    pub done: Tensor,
}

/// The buffer.
pub struct Replay {
    capacity: usize,
    agents: usize,
    obs_dim: usize,
    act_dim: usize,
    len: usize,
    next: usize,
    obs: Vec<f32>,
    act: Vec<f32>,
    rew: Vec<f32>,
    /// Individual rewards `[len][agents]`, when kept (`individual`).
    ind: Vec<f32>,
    individual: bool,
    /// QLB's actions `[len][agents][act_dim]`, when kept (`teacher`).
    teach: Vec<f32>,
    teacher: bool,
    next_obs: Vec<f32>,
    done: Vec<f32>,
    scenario: Vec<u8>,
    rng: rand_pcg::Pcg64Mcg,
    scratch: Scratch,
}

#[derive(Default)]
struct Scratch {
    obs: Vec<f32>,
    act: Vec<f32>,
    rew: Vec<f32>,
    ind: Vec<f32>,
    teach: Vec<f32>,
    next_obs: Vec<f32>,
    done: Vec<f32>,
    idx: Vec<usize>,
}

impl Replay {
    /// An empty buffer for `capacity` transitions.
    pub fn new(capacity: usize, agents: usize, obs_dim: usize, act_dim: usize, seed: u64) -> Self {
        assert!(capacity > 0, "replay capacity must be positive");
        Self {
            capacity,
            agents,
            obs_dim,
            act_dim,
            len: 0,
            next: 0,
            obs: Vec::new(),
            act: Vec::new(),
            rew: Vec::new(),
            ind: Vec::new(),
            individual: false,
            teach: Vec::new(),
            teacher: false,
            next_obs: Vec::new(),
            done: Vec::new(),
            scenario: Vec::new(),
            rng: rand_pcg::Pcg64Mcg::seed_from_u64(seed),
            scratch: Scratch::default(),
        }
    }

    /// This buffer keeping each transition's individual rewards too (decomposed critics):
    /// every pushed transition then carries them, and every batch has them.
    pub fn with_individual(self) -> Self {
        Self { individual: true, ..self }
    }

    /// This buffer keeping QLB's action beside each transition's (behaviour cloning): every
    /// pushed transition then carries it, and every batch has it.
    pub fn with_teacher(self) -> Self {
        Self { teacher: true, ..self }
    }

    /// Transitions held.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Nothing held yet?
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Scenario id of transition `i` (storage order).
    pub fn scenario_of(&self, i: usize) -> u8 {
        self.scenario[i]
    }

    /// Store one transition, overwriting the oldest when full.
    pub fn push(&mut self, t: &Transition<'_>) {
        let (o, a, r) = (self.agents * self.obs_dim, self.agents * self.act_dim, self.agents);
        assert_eq!(t.obs.len(), o, "observation row of the wrong size");
        assert_eq!(t.next_obs.len(), o, "next observation row of the wrong size");
        assert_eq!(t.act.len(), a, "action row of the wrong size");
        assert_eq!(t.rew.len(), r, "reward row of the wrong size");
        let ir = if self.individual { r } else { 0 };
        assert_eq!(t.ind.len(), ir, "individual reward row of the wrong size");
        let ta = if self.teacher { a } else { 0 };
        assert_eq!(t.teach.len(), ta, "teacher action row of the wrong size");
        let d = if t.terminal { 1.0 } else { 0.0 };
        if self.len < self.capacity {
            self.obs.extend_from_slice(t.obs);
            self.act.extend_from_slice(t.act);
            self.rew.extend_from_slice(t.rew);
            self.ind.extend_from_slice(t.ind);
            self.teach.extend_from_slice(t.teach);
            self.next_obs.extend_from_slice(t.next_obs);
            self.done.push(d);
            self.scenario.push(t.scenario);
            self.len += 1;
        } else {
            let i = self.next;
            self.obs[i * o..(i + 1) * o].copy_from_slice(t.obs);
            self.act[i * a..(i + 1) * a].copy_from_slice(t.act);
            self.rew[i * r..(i + 1) * r].copy_from_slice(t.rew);
            self.ind[i * ir..(i + 1) * ir].copy_from_slice(t.ind);
            self.teach[i * ta..(i + 1) * ta].copy_from_slice(t.teach);
            self.next_obs[i * o..(i + 1) * o].copy_from_slice(t.next_obs);
            self.done[i] = d;
            self.scenario[i] = t.scenario;
        }
        self.next = (self.next + 1) % self.capacity;
    }

    /// Indices of a uniform sample (with replacement) of `n` transitions.
    pub fn sample_indices(&mut self, n: usize) -> &[usize] {
        assert!(self.len > 0, "sampling from an empty replay buffer");
        self.scratch.idx.clear();
        for _ in 0..n {
            let i = self.rng.random_range(0..self.len);
            self.scratch.idx.push(i);
        }
        &self.scratch.idx
    }

    /// A uniform minibatch of `n` transitions as tensors.
    pub fn sample(&mut self, n: usize) -> Batch {
        self.sample_indices(n);
        let (o, a, r) = (self.agents * self.obs_dim, self.agents * self.act_dim, self.agents);
        let s = &mut self.scratch;
        let ir = if self.individual { r } else { 0 };
        let ta = if self.teacher { a } else { 0 };
        for buf in [&mut s.obs, &mut s.act, &mut s.rew, &mut s.ind, &mut s.teach] {
            buf.clear();
        }
        s.next_obs.clear();
        s.done.clear();
        for &i in &s.idx {
            s.obs.extend_from_slice(&self.obs[i * o..(i + 1) * o]);
            s.act.extend_from_slice(&self.act[i * a..(i + 1) * a]);
            s.rew.extend_from_slice(&self.rew[i * r..(i + 1) * r]);
            s.ind.extend_from_slice(&self.ind[i * ir..(i + 1) * ir]);
            s.teach.extend_from_slice(&self.teach[i * ta..(i + 1) * ta]);
            s.next_obs.extend_from_slice(&self.next_obs[i * o..(i + 1) * o]);
            s.done.push(self.done[i]);
        }
        let (b, ag) = (n as i64, self.agents as i64);
        Batch {
            obs: Tensor::of_slice(&s.obs).reshape(&[b, ag, self.obs_dim as i64]),
            act: Tensor::of_slice(&s.act).reshape(&[b, ag, self.act_dim as i64]),
            rew: Tensor::of_slice(&s.rew).reshape(&[b, ag]),
            ind: self.individual.then(|| Tensor::of_slice(&s.ind).reshape(&[b, ag])),
            teach: self
                .teacher
                .then(|| Tensor::of_slice(&s.teach).reshape(&[b, ag, self.act_dim as i64])),
            next_obs: Tensor::of_slice(&s.next_obs).reshape(&[b, ag, self.obs_dim as i64]),
            done: Tensor::of_slice(&s.done),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn push_n(r: &mut Replay, n: usize, tag0: f32) {
        for k in 0..n {
            let v = tag0 + k as f32;
            let obs = [v; 2 * 3];
            r.push(&Transition {
                obs: &obs,
                act: &[v; 2 * 9],
                rew: &[v; 2],
                ind: &[],
                teach: &[],
                next_obs: &obs,
                terminal: k % 2 == 0,
                scenario: (k % 4) as u8,
            });
        }
    }

    #[test]
    fn individual_rewards_stay_with_their_transition() {
        let mut r = Replay::new(3, 2, 3, 9, 4).with_individual();
        for k in 0..5 {
            let v = k as f32;
            let obs = [v; 6];
            r.push(&Transition {
                obs: &obs,
                act: &[v; 18],
                rew: &[v; 2],
                ind: &[-v, -2.0 * v],
                teach: &[],
                next_obs: &obs,
                terminal: false,
                scenario: 0,
            });
        }
        let b = r.sample(100);
        let rew: Vec<f32> = Vec::from(&b.rew.select(1, 0));
        let ind = b.ind.expect("a replay with individual rewards samples them");
        let (i0, i1): (Vec<f32>, Vec<f32>) =
            (Vec::from(&ind.select(1, 0)), Vec::from(&ind.select(1, 1)));
        for ((v, a), c) in rew.iter().zip(&i0).zip(&i1) {
            assert!((2.0..=4.0).contains(v), "the oldest two were overwritten: {v}");
            assert_eq!((*a, *c), (-v, -2.0 * v));
        }
        let mut plain = Replay::new(3, 2, 3, 9, 4);
        push_n(&mut plain, 2, 0.0);
        assert!(plain.sample(4).ind.is_none(), "a plain replay keeps none");
    }

    #[test]
    fn teacher_actions_stay_with_their_transition() {
        let mut r = Replay::new(3, 2, 3, 9, 4).with_teacher();
        for k in 0..5 {
            let v = k as f32;
            let obs = [v; 6];
            let teach: Vec<f32> = (0..18).map(|j| v + 0.01 * j as f32).collect();
            r.push(&Transition {
                obs: &obs,
                act: &[v; 18],
                rew: &[v; 2],
                ind: &[],
                teach: &teach,
                next_obs: &obs,
                terminal: false,
                scenario: 0,
            });
        }
        let b = r.sample(100);
        let rew: Vec<f32> = Vec::from(&b.rew.select(1, 0));
        let teach = b.teach.expect("a replay with a teacher samples its actions");
        assert_eq!(teach.size(), vec![100, 2, 9]);
        let last: Vec<f32> = Vec::from(&teach.select(1, 1).select(1, 8));
        for (v, t) in rew.iter().zip(&last) {
            assert!((2.0..=4.0).contains(v), "the oldest two were overwritten: {v}");
            assert!((t - (v + 0.17)).abs() < 1e-6, "guard 1's last entry: {t} for {v}");
        }
        let mut plain = Replay::new(3, 2, 3, 9, 4);
        push_n(&mut plain, 2, 0.0);
        assert!(plain.sample(4).teach.is_none(), "a plain replay keeps none");
    }

    #[test]
    fn ring_overwrites_the_oldest() {
        let mut r = Replay::new(5, 2, 3, 9, 0);
        push_n(&mut r, 7, 0.0);
        assert_eq!(r.len(), 5);
        let b = r.sample(200);
        let tags: Vec<f32> = Vec::from(&b.rew.select(1, 0));
        // Transitions 0 and 1 were overwritten by 5 and 6.
        assert!(tags.iter().all(|&t| (2.0..=6.0).contains(&t)), "{tags:?}");
        // Rows stay aligned: the observation tag equals the reward tag.
        let o: Vec<f32> = Vec::from(&b.obs.select(1, 1).select(1, 2));
        assert_eq!(o, tags);
        let d: Vec<f32> = Vec::from(&b.done);
        for (t, d) in tags.iter().zip(d) {
            assert_eq!(d, if (*t as usize).is_multiple_of(2) { 1.0 } else { 0.0 });
        }
    }

    #[test]
    fn sampling_is_uniform_over_the_buffer() {
        let n = 50;
        let mut r = Replay::new(n, 2, 3, 9, 1);
        push_n(&mut r, n, 0.0);
        let draws = 200_000;
        let mut counts = vec![0usize; n];
        for &i in r.sample_indices(draws) {
            counts[i] += 1;
        }
        // Chi-square with 49 degrees of freedom: 99.9% quantile is about 85.
        let e = draws as f64 / n as f64;
        let chi2: f64 = counts.iter().map(|&c| (c as f64 - e).powi(2) / e).sum();
        assert!(chi2 < 85.0, "chi2 = {chi2}");
        assert!(counts.iter().all(|&c| c > 0));
    }

    #[test]
    fn scenario_ids_are_kept() {
        let mut r = Replay::new(8, 2, 3, 9, 2);
        push_n(&mut r, 8, 0.0);
        let ids: Vec<u8> = (0..8).map(|i| r.scenario_of(i)).collect();
        assert_eq!(ids, [0, 1, 2, 3, 0, 1, 2, 3]);
    }
}
