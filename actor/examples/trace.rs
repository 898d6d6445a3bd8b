//! Print a scene's state every few steps: `cargo run --release --example trace -- SCENARIO`.
use bodyguard_actor::control::{Controller, QlbController};
use bodyguard_actor::{VecEnv, VecEnvConfig};
use bodyguard_shared::ACT_DIM;

fn main() {
    let name = std::env::args().nth(1).unwrap_or_else(|| "shopping-mall".into());
    let every: u32 = std::env::args().nth(2).and_then(|s| s.parse().ok()).unwrap_or(20);
    let cfg = VecEnvConfig::new(&name, 1).expect("scenario");
    let mut envs = VecEnv::new(&cfg);
    envs.reset(1, Some(1));
    let mut qlb = QlbController::new(&cfg.sim);
    let mut a = vec![0.0; 4 * ACT_DIM];
    for _ in 0..500 {
        qlb.act(&envs, &mut a);
        let out = envs.step(&a);
        if !out.finished.is_empty() {
            break;
        }
        let rt = out.rt[0];
        let s = &envs.envs()[0].scene;
        if s.t.is_multiple_of(every) {
            let f = |v: &[bodyguard_actor::geom::V2]| {
                v.iter().map(|p| format!("({:+.2},{:+.2})", p.x, p.y)).collect::<Vec<_>>().join(" ")
            };
            println!(
                "t={} rt={:.3} vip=({:+.2},{:+.2}) respawns={}",
                s.t,
                rt,
                s.vip().x,
                s.vip().y,
                s.respawns
            );
            println!("  guards {}", f(s.guard_pos()));
            println!("  bys    {}", f(s.bystander_pos()));
            println!(
                "  modes  {:?}",
                s.walkers.iter().map(|w| (w.mode, w.counter)).collect::<Vec<_>>()
            );
        }
    }
}
