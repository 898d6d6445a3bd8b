//! n-step transitions for the off-policy learners (the lever `[learn] n_step`): a row
//! `o_t | a_t | R_t | o_{t+n} | terminal` with `R_t = sum_{m<n} gamma^m r_{t+m}`, so the
//! learner bootstraps with `gamma^n Q'(o_{t+n}, mu'(o_{t+n}))` and a reward reaches the value
//! of the action n steps before it in one update instead of n.
//!
//! Each env keeps its last steps (at most n) until their window is complete:
//! - a step that ends no episode completes the oldest window (exactly n rewards): one row,
//!   bootstrapped from the observation after the step;
//! - the goal (a terminal ending) completes every window still open: no bootstrap follows, so
//!   a window cut short by the goal is exact;
//! - a time limit completes only the oldest window, and only if it holds n rewards. The n - 1
//!   shorter ones would need `gamma^m` with m < n, which a row does not carry: they are
//!   dropped (n - 1 rows of an episode that runs to its time limit; 2 of 500 at n = 3).
//!
//! So an env emits 0 to n rows per step; the learner counts the rows it receives as env steps,
//! (n - 1) fewer than the simulator ran per time-limited episode and per env at the start.
//! With n = 1 the rows are exactly [`crate::env::write_rows`]'s.

use crate::env::{Ending, StepOut};
use bodyguard_shared::config::LearnConfig;
use bodyguard_shared::{Row, RowLayout};

/// The open windows of K envs.
pub struct NStep {
    rl: RowLayout,
    n: usize,
    gamma: f32,
    k: usize,
    /// Per env, a ring of n steps: observation, action and reward of each, `[K][n][..]`.
    obs: Vec<f32>,
    act: Vec<f32>,
    rew: Vec<f32>,
    /// Per env, the ring slot of its oldest open step and how many steps are open.
    start: Vec<usize>,
    open: Vec<usize>,
    /// One window's discounted reward sum, `[agents]`.
    ret: Vec<f32>,
}

impl NStep {
    /// Windows of `n` steps (n >= 1) with discount `gamma`, for K envs writing off-policy rows
    /// of `rl`.
    pub fn new(rl: RowLayout, n: usize, gamma: f32, k: usize) -> Self {
        assert!(n >= 1, "an n-step window holds at least one step");
        assert!(!rl.on_policy, "n-step rows are for off-policy learners");
        assert!(!rl.individual, "n-step rows carry no individual rewards");
        assert!(!rl.teacher, "n-step rows carry no teacher actions");
        let (o, a) = (rl.agents * rl.obs_dim, rl.agents * rl.act_dim);
        Self {
            rl,
            n,
            gamma,
            k,
            obs: vec![0.0; k * n * o],
            act: vec![0.0; k * n * a],
            rew: vec![0.0; k * n * rl.agents],
            start: vec![0; k],
            open: vec![0; k],
            ret: vec![0.0; rl.agents],
        }
    }

    /// The windows a run's config asks for, for K envs writing rows of `rl`: `Some` only when
    /// `[learn] n_step` > 1 and the rows are off-policy (on-policy learners refuse n > 1 in
    /// config validation; with n = 1 rows go straight through [`crate::env::write_rows`]).
    pub fn for_run(rl: RowLayout, learn: &LearnConfig, k: usize) -> Option<Self> {
        (learn.n_step > 1 && !rl.on_policy)
            .then(|| Self::new(rl, learn.n_step, learn.gamma as f32, k))
    }

    /// The most rows one step can complete (every env's goal with n steps open).
    pub fn max_rows(&self) -> usize {
        self.k * self.n
    }

    /// The most rows one step of K envs writes, with these windows or without (one per env).
    pub fn step_capacity(windows: Option<&Self>, k: usize) -> usize {
        windows.map_or(k, Self::max_rows)
    }

    /// Rows of one env that a step with this ending completes, with `open` steps open before it.
    fn completes(&self, open: usize, done: bool, ending: Ending) -> usize {
        let open = open + 1;
        match (done, ending) {
            (true, Ending::GoalReached) => open,
            _ => usize::from(open == self.n),
        }
    }

    /// How many rows [`NStep::push`] will write for this step (to size the buffer first).
    pub fn rows_for(&self, out: &StepOut<'_>) -> usize {
        (0..self.k).map(|e| self.completes(self.open[e], out.dones[e], out.endings[e])).sum()
    }

    /// Record one step of the K envs (the observations acted on, the actions given, what the
    /// step returned) and write the rows it completes into `buf`, which must hold exactly
    /// [`NStep::rows_for`] rows. Returns the number of rows written.
    pub fn push(
        &mut self,
        prev: &[f32],
        actions: &[f32],
        out: &StepOut<'_>,
        buf: &mut [f32],
    ) -> usize {
        let rl = self.rl;
        let (o, a, g) = (rl.agents * rl.obs_dim, rl.agents * rl.act_dim, rl.agents);
        let n = self.n;
        assert_eq!(buf.len(), self.rows_for(out) * rl.len(), "buffer of the wrong size");
        let mut rows = buf.chunks_exact_mut(rl.len());
        let mut written = 0;
        for e in 0..self.k {
            let emit = self.completes(self.open[e], out.dones[e], out.endings[e]);
            // Store this step in the slot after the open ones.
            let slot = (self.start[e] + self.open[e]) % n;
            let at = e * n + slot;
            self.obs[at * o..(at + 1) * o].copy_from_slice(&prev[e * o..(e + 1) * o]);
            self.act[at * a..(at + 1) * a].copy_from_slice(&actions[e * a..(e + 1) * a]);
            self.rew[at * g..(at + 1) * g].copy_from_slice(&out.rewards[e * g..(e + 1) * g]);
            self.open[e] += 1;
            let terminal = out.dones[e] && out.endings[e] == Ending::GoalReached;
            let next = if out.dones[e] { out.final_obs } else { out.obs };
            let next = &next[e * o..(e + 1) * o];
            for j in 0..emit {
                let first = e * n + (self.start[e] + j) % n;
                // R = sum over the window's steps of gamma^m r, newest first.
                self.ret.fill(0.0);
                for m in (j..self.open[e]).rev() {
                    let s = e * n + (self.start[e] + m) % n;
                    for (r, x) in self.ret.iter_mut().zip(&self.rew[s * g..(s + 1) * g]) {
                        *r = x + self.gamma * *r;
                    }
                }
                let row = Row {
                    obs: &self.obs[first * o..(first + 1) * o],
                    act: &self.act[first * a..(first + 1) * a],
                    rew: &self.ret,
                    ind: &[],
                    teach: &[],
                    next_obs: next,
                    terminal,
                    logp: &[],
                    done: terminal,
                };
                rl.write(rows.next().expect("buffer sized by rows_for"), &row);
                written += 1;
            }
            if out.dones[e] {
                // The episode is over: windows not emitted are dropped.
                self.start[e] = 0;
                self.open[e] = 0;
            } else if emit == 1 {
                self.start[e] = (self.start[e] + 1) % n;
                self.open[e] -= 1;
            }
        }
        written
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::write_rows;

    /// One agent, one-float observations and actions: rows are 5 floats.
    fn tiny() -> RowLayout {
        RowLayout {
            agents: 1,
            obs_dim: 1,
            act_dim: 1,
            on_policy: false,
            individual: false,
            teacher: false,
        }
    }

    /// A step of one env: observation acted on `t`, reward `r`, next observation `t + 1`.
    fn step(ns: &mut NStep, t: f32, r: f32, ending: Ending) -> Vec<[f32; 5]> {
        let done = ending != Ending::Running;
        let (obs, fin) = if done { ([100.0], [t + 1.0]) } else { ([t + 1.0], [0.0]) };
        let out = StepOut {
            obs: &obs,
            rewards: &[r],
            individual: &[0.0],
            dones: &[done],
            final_obs: &fin,
            endings: &[ending],
            rt: &[0.0],
            tt: &[0.0],
            finished: &[],
        };
        let mut buf = vec![0.0f32; ns.rows_for(&out) * 5];
        let wrote = ns.push(&[t], &[10.0 * t], &out, &mut buf);
        assert_eq!(wrote * 5, buf.len());
        buf.chunks_exact(5).map(|r| r.try_into().unwrap()).collect()
    }

    #[test]
    fn windows_sum_n_discounted_rewards_and_bootstrap_from_n_steps_on() {
        let mut ns = NStep::new(tiny(), 3, 0.5, 1);
        assert_eq!(ns.max_rows(), 3);
        // Rows are [obs, act, R, next obs, terminal].
        assert!(step(&mut ns, 0.0, 1.0, Ending::Running).is_empty());
        assert!(step(&mut ns, 1.0, 2.0, Ending::Running).is_empty());
        assert_eq!(step(&mut ns, 2.0, 3.0, Ending::Running), [[0.0, 0.0, 2.75, 3.0, 0.0]]);
        assert_eq!(step(&mut ns, 3.0, 4.0, Ending::Running), [[1.0, 10.0, 4.5, 4.0, 0.0]]);
        // The goal closes the three open windows, each with the rewards left in it, terminal.
        assert_eq!(
            step(&mut ns, 4.0, 5.0, Ending::GoalReached),
            [[2.0, 20.0, 6.25, 5.0, 1.0], [3.0, 30.0, 6.5, 5.0, 1.0], [4.0, 40.0, 5.0, 5.0, 1.0]]
        );
        // A new episode: a time limit after 3 steps completes the one full window, bootstrapped
        // from the final observation (not terminal); after 2 steps it completes none.
        assert!(step(&mut ns, 10.0, 1.0, Ending::Running).is_empty());
        assert!(step(&mut ns, 11.0, 1.0, Ending::Running).is_empty());
        assert_eq!(step(&mut ns, 12.0, 2.0, Ending::TimeLimit), [[10.0, 100.0, 2.0, 13.0, 0.0]]);
        assert!(step(&mut ns, 20.0, 1.0, Ending::Running).is_empty());
        assert!(step(&mut ns, 21.0, 1.0, Ending::TimeLimit).is_empty());
        // And the next episode starts with no window open.
        assert!(step(&mut ns, 30.0, 1.0, Ending::Running).is_empty());
        assert_eq!(step(&mut ns, 31.0, 1.0, Ending::GoalReached).len(), 2);
    }

    #[test]
    fn one_step_windows_are_the_plain_rows_of_real_episodes() {
        use crate::{VecEnv, VecEnvConfig};
        use bodyguard_shared::{NetLayout, ACT_DIM, N_GUARDS};
        let k = 3;
        let mut v = VecEnv::new(&VecEnvConfig {
            scenario: 1,
            num_envs: k,
            with_guards: true,
            onehot: true,
            sim: bodyguard_shared::SimConfig { max_steps: 4, ..Default::default() },
        });
        v.reset(5, None);
        let layout = NetLayout {
            agents: N_GUARDS,
            obs_dim: v.obs_dim(),
            act_dim: ACT_DIM,
            hidden: 8,
            shared: false,
            critic: bodyguard_shared::Critic::Q,
        };
        let rl = RowLayout::new(&layout, false);
        let mut ns = NStep::new(rl, 1, 0.9, k);
        let (mut plain, mut windows) = (vec![0.0f32; k * rl.len()], vec![0.0f32; k * rl.len()]);
        let actions: Vec<f32> = (0..k * N_GUARDS * ACT_DIM).map(|i| (i % 5) as f32 / 4.0).collect();
        // Nine steps: two time limits per env.
        for _ in 0..9 {
            let prev = v.obs().to_vec();
            let out = v.step(&actions);
            write_rows(&rl, &mut plain, &prev, &actions, &[], &[], &out);
            assert_eq!(ns.rows_for(&out), k);
            assert_eq!(ns.push(&prev, &actions, &out, &mut windows), k);
            assert_eq!(plain, windows);
        }
    }

    #[test]
    fn k_envs_keep_their_own_windows() {
        // Two envs in step, the second's episode ends at the goal at step 2: it emits its two
        // windows there; the first emits its first at step 3.
        let mut ns = NStep::new(tiny(), 3, 1.0, 2);
        let mut push = |t: f32, endings: [Ending; 2]| {
            let dones = endings.map(|e| e != Ending::Running);
            let out = StepOut {
                obs: &[t + 1.0, t + 1.0],
                rewards: &[1.0, 2.0],
                individual: &[0.0; 2],
                dones: &dones,
                final_obs: &[-1.0, -2.0],
                endings: &endings,
                rt: &[0.0; 2],
                tt: &[0.0; 2],
                finished: &[],
            };
            let mut buf = vec![0.0f32; ns.rows_for(&out) * 5];
            ns.push(&[t, t], &[0.0, 0.0], &out, &mut buf);
            buf
        };
        assert!(push(0.0, [Ending::Running; 2]).is_empty());
        assert_eq!(
            push(1.0, [Ending::Running, Ending::GoalReached]),
            [0.0, 0.0, 4.0, -2.0, 1.0, 1.0, 0.0, 2.0, -2.0, 1.0]
        );
        assert_eq!(push(2.0, [Ending::Running; 2]), [0.0, 0.0, 3.0, 3.0, 0.0]);
    }
}
