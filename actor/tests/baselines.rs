//! The hand-engineered baseline must beat the trivial ones, by a margin the CI can tell.

// Scenario ids are what these tests iterate over; indexing the registry by id reads best.
#![allow(clippy::needless_range_loop)]

use bodyguard_actor::control::{scripted, ControllerKind};
use bodyguard_actor::eval::{run_episodes, summarise, EvalRow};
use bodyguard_actor::{N_SCENARIOS, REGISTRY};
use bodyguard_shared::SimConfig;

fn eval(id: usize, kind: ControllerKind, episodes: u64) -> EvalRow {
    let sim = SimConfig::default();
    let mut c = scripted(kind, &sim, 77);
    let eps = run_episodes(id, c.as_mut(), kind.has_guards(), false, episodes, 2024, &sim);
    summarise(id, &kind.to_string(), &eps, sim.layouts)
}

#[test]
fn qlb_beats_random_and_no_bodyguards_on_every_scenario() {
    for id in 0..N_SCENARIOS {
        let qlb = eval(id, ControllerKind::Qlb, 80);
        for other in [ControllerKind::Random, ControllerKind::None] {
            let o = eval(id, other, 80);
            // QLB holds its ring (its target is at 0.2, the ring's inner edge) and screens:
            // it removes a share of the threat no scattered team does.
            assert!(
                qlb.cover_frac > o.cover_frac + 0.2 && qlb.ring_frac > o.ring_frac,
                "{}: qlb cover {:.2} ring {:.2} vs {other} cover {:.2} ring {:.2}",
                REGISTRY[id].name,
                qlb.cover_frac,
                qlb.ring_frac,
                o.cover_frac,
                o.ring_frac
            );
            assert!(
                qlb.avg_rt + qlb.avg_rt_ci95 < o.avg_rt - o.avg_rt_ci95,
                "{}: qlb {:.4} ± {:.4} vs {} {:.4} ± {:.4}",
                REGISTRY[id].name,
                qlb.avg_rt,
                qlb.avg_rt_ci95,
                other,
                o.avg_rt,
                o.avg_rt_ci95
            );
        }
    }
}

#[test]
fn without_bodyguards_residual_threat_is_total_threat() {
    for id in 0..N_SCENARIOS {
        let r = eval(id, ControllerKind::None, 4);
        assert_eq!(r.avg_rt, r.avg_tt, "{}", REGISTRY[id].name);
        assert!(r.avg_tt > 0.0, "{}: no threat at all", REGISTRY[id].name);
    }
}
