//! What the launcher knows of every process's counters, from their status messages.
//!
//! A status message ([`LearnerStatus`], [`ActorStatus`]) carries cumulative counters of one
//! process incarnation: the learner's epoch, or an actor's (id, generation). Each message only ever replaces the entry of its
//! own incarnation, and only with a newer report of it (by the sender's uptime), so the order
//! in which the launcher drains them cannot lose or double-count anything: a late message of
//! a dead generation, drained after its replacement's first one, updates the dead
//! generation's entry and nothing else. Totals are sums over the entries, taken at the end.
//!
//! What a killed process did after its last status message is not in here (it is known only
//! to the learner, which counts what it received).

use bodyguard_shared::ipc::{ActorStatus, LearnerStatus};
use std::collections::BTreeMap;

/// Newest report of one process incarnation, and how many reports it sent.
#[derive(Debug, Clone, Copy)]
pub(crate) struct Report {
    pub last: ActorStatus,
    pub reports: u64,
}

/// Counters summed over several generations of one actor.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub(crate) struct Sum {
    pub generations: u64,
    pub batches: u64,
    pub dropped: u64,
    pub env_steps: u64,
    pub episodes: u64,
}

impl Sum {
    fn add(&mut self, s: &ActorStatus) {
        self.generations += 1;
        self.batches += s.batches_sent;
        self.dropped += s.batches_dropped;
        self.env_steps += s.env_steps;
        self.episodes += s.episodes;
    }
}

/// The newest counters of the learner and of every generation of every actor.
#[derive(Debug, Default)]
pub(crate) struct Counters {
    /// The newest learner incarnation's newest report.
    pub learner: LearnerStatus,
    /// (actor id, generation) -> its newest report.
    actors: BTreeMap<(u32, u64), Report>,
}

impl Counters {
    /// Take one learner status message, whatever the order it arrives in.
    pub fn absorb_learner(&mut self, s: LearnerStatus) {
        // A restarted learner reports counters continued from its checkpoint; a late message
        // of its dead predecessor must not overwrite them. Within one incarnation counters
        // only grow, and so does the sender's uptime.
        let l = &self.learner;
        if s.epoch > l.epoch || (s.epoch == l.epoch && s.uptime_s >= l.uptime_s) {
            self.learner = s;
        }
    }

    /// Take one actor status message, whatever the order it arrives in.
    pub fn absorb_actor(&mut self, s: ActorStatus) {
        self.actors
            .entry((s.id, s.generation))
            .and_modify(|r| {
                r.reports += 1;
                if s.uptime_s >= r.last.uptime_s {
                    r.last = s;
                }
            })
            .or_insert(Report { last: s, reports: 1 });
    }

    /// Ids of the actors that reported at least once.
    pub fn actor_ids(&self) -> Vec<u32> {
        let mut ids: Vec<u32> = self.actors.keys().map(|k| k.0).collect();
        ids.dedup();
        ids
    }

    /// Every generation of actor `id` that reported, oldest first.
    pub fn generations(&self, id: u32) -> impl Iterator<Item = (u64, &Report)> + '_ {
        self.actors.range((id, 0)..=(id, u64::MAX)).map(|(k, r)| (k.1, r))
    }

    /// The newest generation of actor `id` that reported.
    pub fn current(&self, id: u32) -> Option<&Report> {
        self.generations(id).last().map(|(_, r)| r)
    }

    /// Counters of actor `id`'s generations before its newest reporting one, as each last
    /// reported; `None` when only one generation reported.
    pub fn earlier(&self, id: u32) -> Option<Sum> {
        let newest = self.generations(id).last()?.0;
        let mut sum = Sum::default();
        for (_, r) in self.generations(id).filter(|(g, _)| *g < newest) {
            sum.add(&r.last);
        }
        (sum.generations > 0).then_some(sum)
    }

    /// Batches sent and dropped by every generation of every actor, as last reported.
    pub fn actor_totals(&self) -> (u64, u64) {
        let sum = |(b, d), r: &Report| (b + r.last.batches_sent, d + r.last.batches_dropped);
        self.actors.values().fold((0, 0), sum)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Report number `n` of actor `id`, generation `generation`: every counter is a function
    /// of (generation, n), so a lost or doubled report shows in the totals.
    fn report(id: u32, generation: u64, n: u64) -> ActorStatus {
        ActorStatus {
            id,
            generation,
            batches_sent: 100 * (generation + 1) * n,
            batches_dropped: generation + n,
            env_steps: 400 * (generation + 1) * n,
            episodes: n,
            uptime_s: 0.5 * n as f64,
            ..ActorStatus::default()
        }
    }

    /// Counters fed actor 0's reports `(generation, n)` in the order given.
    fn fed(order: &[(u64, u64)]) -> Counters {
        let mut c = Counters::default();
        for &(generation, n) in order {
            c.absorb_actor(report(0, generation, n));
        }
        c
    }

    /// Actor 0's generation 0 reported 1..=3, then died; generation 1 reported 1..=2.
    fn expected(c: &Counters) {
        assert_eq!(c.current(0).unwrap().last.generation, 1);
        assert_eq!(c.current(0).unwrap().last.batches_sent, 400);
        let e = c.earlier(0).unwrap();
        assert_eq!(
            e,
            Sum { generations: 1, batches: 300, dropped: 3, env_steps: 1200, episodes: 3 }
        );
        assert_eq!(c.actor_totals(), (300 + 400, 3 + 3));
        assert_eq!(c.generations(0).map(|(_, r)| r.reports).collect::<Vec<_>>(), [3, 2]);
    }

    #[test]
    fn in_order() {
        expected(&fed(&[(0, 1), (0, 2), (0, 3), (1, 1), (1, 2)]));
    }

    #[test]
    fn the_dead_generations_last_report_drained_after_its_replacements() {
        // The launcher restarts the actor before it drains the dead one's last message: the
        // new generation's reports come first, the stale one after them.
        expected(&fed(&[(0, 1), (0, 2), (1, 1), (1, 2), (0, 3)]));
    }

    #[test]
    fn a_generation_whose_only_report_comes_after_the_next_ones() {
        // Killed right after its first report, which was still queued when the launcher
        // noticed the death: the case that lost a whole generation before.
        let c = fed(&[(1, 1), (0, 1), (1, 2)]);
        assert_eq!(c.current(0).unwrap().last.generation, 1);
        let e = c.earlier(0).unwrap();
        assert_eq!((e.generations, e.batches, e.env_steps), (1, 100, 400));
        assert_eq!(c.actor_totals().0, 100 + 400);
    }

    #[test]
    fn reports_out_of_order_within_a_generation_keep_the_newest() {
        expected(&fed(&[(0, 2), (0, 3), (0, 1), (1, 2), (1, 1)]));
    }

    #[test]
    fn every_order_of_two_generations_and_other_actors_gives_the_same_totals() {
        // All interleavings that keep each generation's own reports in order, plus another
        // actor in between: the totals never change.
        let a: Vec<ActorStatus> = (1..=3).map(|n| report(0, 0, n)).collect();
        let b: Vec<ActorStatus> = (1..=2).map(|n| report(0, 1, n)).collect();
        let other = report(1, 0, 5);
        let total = a.len() + b.len();
        for mask in 0u32..(1 << total) {
            if mask.count_ones() as usize != a.len() {
                continue;
            }
            let (mut i, mut j) = (0, 0);
            let mut c = Counters::default();
            for bit in 0..total {
                if bit == 2 {
                    c.absorb_actor(other);
                }
                if mask & (1 << bit) != 0 {
                    c.absorb_actor(a[i]);
                    i += 1;
                } else {
                    c.absorb_actor(b[j]);
                    j += 1;
                }
            }
            assert_eq!(c.actor_ids(), [0, 1]);
            let (sent, dropped) = c.actor_totals();
            assert_eq!((sent, dropped), (300 + 400 + 500, 3 + 3 + 5), "order {mask:b}");
            expected_without_other(&c);
        }
    }

    fn expected_without_other(c: &Counters) {
        assert_eq!(c.current(0).unwrap().last.batches_sent, 400);
        assert_eq!(c.earlier(0).unwrap().batches, 300);
        assert!(c.earlier(1).is_none());
    }

    #[test]
    fn a_late_message_of_a_dead_learner_is_ignored() {
        let mut c = Counters::default();
        let l = |epoch, updates, up| LearnerStatus {
            epoch,
            updates,
            uptime_s: up,
            ..LearnerStatus::default()
        };
        c.absorb_learner(l(0, 50, 3.0));
        c.absorb_learner(l(1, 40, 0.5));
        c.absorb_learner(l(0, 55, 3.5));
        assert_eq!((c.learner.epoch, c.learner.updates), (1, 40));
        c.absorb_learner(l(1, 45, 1.0));
        assert_eq!(c.learner.updates, 45);
    }
}
