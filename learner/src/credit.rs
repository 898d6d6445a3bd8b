//! Credit-based flow control, the learner's side: how far each actor may run ahead of what
//! has arrived here. Credit counts in each actor's own batch sequence numbers (from the
//! transition headers), so the two sides never disagree about a base: an actor may send batch
//! `seq` while `seq < allow`. An actor none of whose batches has arrived yet (or of whose
//! current generation, after a restart) is not limited, so a start never waits on a grant.

use bodyguard_shared::ipc::{CreditMsg, MAX_ACTORS, TRANSITION_BUFFER};

/// Batches an actor may have in flight beyond the last one received: `headroom` env steps in
/// batches of `envs` rows, at least one, and never more than half the learner's receive
/// buffer (so a learner busy with an update does not lose batches to a full buffer).
pub fn headroom_batches(headroom_env_steps: u64, envs: usize) -> u64 {
    headroom_env_steps.div_ceil(envs.max(1) as u64).clamp(1, TRANSITION_BUFFER as u64 / 2)
}

/// The grants of one learner incarnation.
#[derive(Debug, Clone)]
pub struct Credit {
    grant: CreditMsg,
    next_seq: [u64; MAX_ACTORS],
    headroom: u64,
    actors: usize,
}

impl Credit {
    /// Grants for `actors` actors (at most [`MAX_ACTORS`]) of learner incarnation `epoch`,
    /// each `headroom` batches ahead of its last received batch.
    pub fn new(epoch: u64, actors: usize, headroom: u64) -> Self {
        let mut grant = CreditMsg { epoch, ..CreditMsg::default() };
        grant.allow.fill(u64::MAX);
        Credit { grant, next_seq: [u64::MAX; MAX_ACTORS], headroom, actors: actors.min(MAX_ACTORS) }
    }

    /// The first grant: nobody limited.
    pub fn initial(&self) -> CreditMsg {
        self.grant
    }

    /// Batch `seq` of `actor`'s generation `generation` arrived (ids beyond the table are
    /// ignored: the batch check refuses them anyway).
    pub fn received(&mut self, actor: u32, generation: u32, seq: u64) {
        let i = actor as usize;
        if i < MAX_ACTORS {
            self.grant.generation[i] = generation;
            // Saturates: u64::MAX is "nothing received", so a batch numbered u64::MAX - 1 or
            // above leaves its actor unlimited rather than wrapping the count.
            self.next_seq[i] = seq.saturating_add(1);
        }
    }

    /// The grant to send now. `behind`: the learner owes updates, so no actor may send past
    /// what has arrived (it waits until the learner catches up).
    pub fn grant(&mut self, behind: bool) -> CreditMsg {
        for (allow, &next) in self.grant.allow.iter_mut().zip(&self.next_seq).take(self.actors) {
            *allow = match next {
                u64::MAX => u64::MAX,
                n if behind => n,
                n => n.saturating_add(self.headroom),
            };
        }
        self.grant
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn headroom_is_whole_batches_at_least_one_and_at_most_half_the_buffer() {
        assert_eq!(headroom_batches(0, 8), 1);
        assert_eq!(headroom_batches(17, 8), 3);
        assert_eq!(headroom_batches(64, 8), 8);
        assert_eq!(headroom_batches(u64::MAX / 2, 8), TRANSITION_BUFFER as u64 / 2);
        assert_eq!(headroom_batches(10, 0), 10, "no envs is read as batches of one row");
    }

    #[test]
    fn unseen_actors_are_unlimited_seen_ones_get_headroom_and_none_when_behind() {
        let mut c = Credit::new(3, 2, 4);
        let g = c.initial();
        assert_eq!((g.epoch, g.allow[0], g.allow[1]), (3, u64::MAX, u64::MAX));
        c.received(1, 2, 9);
        let g = c.grant(false);
        assert_eq!(g.allow[0], u64::MAX, "actor 0 sent nothing yet");
        assert_eq!((g.allow[1], g.generation[1]), (14, 2), "batches 10..14 may follow 9");
        let g = c.grant(true);
        assert_eq!(g.allow[1], 10, "behind: nothing beyond what arrived");
        // A restarted actor (generation 3) starts its numbering again.
        c.received(1, 3, 0);
        let g = c.grant(false);
        assert_eq!((g.allow[1], g.generation[1]), (5, 3));
    }

    #[test]
    fn actors_beyond_the_run_or_the_table_are_left_alone() {
        let mut c = Credit::new(0, 1, 2);
        c.received(1, 0, 5); // not an actor of this run: recorded, never granted
        c.received(MAX_ACTORS as u32, 0, 5); // beyond the table: ignored
        let g = c.grant(false);
        assert_eq!(g.allow[0], u64::MAX);
        assert_eq!(g.allow[1], u64::MAX, "only the run's actors are limited");
    }
}
