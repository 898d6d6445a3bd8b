//! Animated GIF of one episode: arena, landmarks, walls and rope, the VIP and its goal, the
//! bodyguards, the bystanders coloured by their chance of attack (covered ones ringed), the
//! threat range, and RT_t in the header.

use crate::control::Controller;
use crate::env::{VecEnv, VecEnvConfig};
use crate::geom::V2;
use crate::scene::{Scene, ROPE_RADIUS, VIP, WALL_RADIUS};
use crate::threat::{covered, p_attack};
use bodyguard_shared::{SimConfig, ACT_DIM};
use std::io::Write;

/// Side of the square arena view, in pixels.
const VIEW: usize = 360;
/// Height of the header band.
const HEADER: usize = 28;
/// Half-width of the world region shown (a little beyond the arena, to show the street's ends).
const EXTENT: f32 = 1.1;

const BG: u8 = 0;
const FLOOR: u8 = 1;
const BORDER: u8 = 2;
const LANDMARK: u8 = 3;
const WALL: u8 = 4;
const ROPE: u8 = 5;
const VIP_C: u8 = 6;
const GOAL: u8 = 7;
const GUARD: u8 = 8;
const TEXT: u8 = 9;
const COVER: u8 = 10;
const RANGE: u8 = 11;
const BAR: u8 = 12;
const UNRULY: u8 = 13;
/// First of the bystander colour ramp (chance of attack 0 -> 1).
const RAMP: u8 = 16;
const RAMP_LEN: u8 = 32;

/// The RGB palette (256 entries) of every frame's indexed pixels.
pub fn palette() -> Vec<u8> {
    let mut p = vec![0u8; 256 * 3];
    let fixed: [(u8, [u8; 3]); 14] = [
        (BG, [24, 24, 32]),
        (FLOOR, [44, 46, 60]),
        (BORDER, [110, 110, 130]),
        (LANDMARK, [130, 130, 150]),
        (WALL, [170, 170, 170]),
        (ROPE, [210, 40, 50]),
        (VIP_C, [255, 210, 0]),
        (GOAL, [70, 220, 90]),
        (GUARD, [60, 140, 255]),
        (TEXT, [240, 240, 240]),
        (COVER, [255, 255, 255]),
        (RANGE, [95, 62, 70]),
        (BAR, [255, 90, 60]),
        (UNRULY, [255, 0, 255]),
    ];
    for (i, c) in fixed {
        p[i as usize * 3..i as usize * 3 + 3].copy_from_slice(&c);
    }
    for k in 0..RAMP_LEN {
        let t = k as f32 / (RAMP_LEN - 1) as f32;
        let c = [(120.0 + 135.0 * t) as u8, (170.0 * (1.0 - t)) as u8, (120.0 * (1.0 - t)) as u8];
        let i = (RAMP + k) as usize;
        p[i * 3..i * 3 + 3].copy_from_slice(&c);
    }
    p
}

/// 3x5 glyphs, one row per 3 bits, top row first.
pub fn glyph(c: char) -> [u8; 5] {
    match c.to_ascii_uppercase() {
        '0' => [7, 5, 5, 5, 7],
        '1' => [2, 6, 2, 2, 7],
        '2' => [7, 1, 7, 4, 7],
        '3' => [7, 1, 7, 1, 7],
        '4' => [5, 5, 7, 1, 1],
        '5' => [7, 4, 7, 1, 7],
        '6' => [7, 4, 7, 5, 7],
        '7' => [7, 1, 1, 1, 1],
        '8' => [7, 5, 7, 5, 7],
        '9' => [7, 5, 7, 1, 7],
        '.' => [0, 0, 0, 0, 2],
        '=' => [0, 7, 0, 7, 0],
        '-' => [0, 0, 7, 0, 0],
        ':' => [0, 2, 0, 2, 0],
        '(' => [1, 2, 2, 2, 1],
        ')' => [4, 2, 2, 2, 4],
        '+' => [0, 2, 7, 2, 0],
        '/' => [1, 1, 2, 4, 4],
        '_' => [0, 0, 0, 0, 7],
        ',' => [0, 0, 0, 2, 4],
        '%' => [5, 1, 2, 4, 5],
        'A' => [2, 5, 7, 5, 5],
        'B' => [6, 5, 6, 5, 6],
        'C' => [3, 4, 4, 4, 3],
        'D' => [6, 5, 5, 5, 6],
        'E' => [7, 4, 6, 4, 7],
        'F' => [7, 4, 6, 4, 4],
        'G' => [3, 4, 5, 5, 3],
        'H' => [5, 5, 7, 5, 5],
        'I' => [7, 2, 2, 2, 7],
        'J' => [1, 1, 1, 5, 2],
        'K' => [5, 5, 6, 5, 5],
        'L' => [4, 4, 4, 4, 7],
        'M' => [5, 7, 7, 5, 5],
        'N' => [6, 5, 5, 5, 5],
        'O' => [2, 5, 5, 5, 2],
        'P' => [6, 5, 6, 4, 4],
        'Q' => [2, 5, 5, 6, 3],
        'R' => [6, 5, 6, 5, 5],
        'S' => [3, 4, 2, 1, 6],
        'T' => [7, 2, 2, 2, 2],
        'U' => [5, 5, 5, 5, 7],
        'V' => [5, 5, 5, 5, 2],
        'W' => [5, 5, 7, 7, 5],
        'X' => [5, 5, 2, 5, 5],
        'Y' => [5, 5, 2, 2, 2],
        'Z' => [7, 1, 2, 4, 7],
        _ => [0; 5],
    }
}

/// An indexed-colour raster (also used for the learning-curve plots).
#[derive(Clone)]
pub struct Canvas {
    /// Width in pixels.
    pub w: usize,
    /// Height in pixels.
    pub h: usize,
    /// Palette indices, row-major.
    pub px: Vec<u8>,
}

impl Canvas {
    /// A canvas filled with palette index 0.
    pub fn new(w: usize, h: usize) -> Self {
        Self { w, h, px: vec![BG; w * h] }
    }

    /// Set one pixel (clipped).
    pub fn set(&mut self, x: i32, y: i32, c: u8) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            self.px[y as usize * self.w + x as usize] = c;
        }
    }

    /// A line from (x0, y0) to (x1, y1), `width` pixels thick.
    pub fn line(&mut self, (x0, y0): (f32, f32), (x1, y1): (f32, f32), width: i32, c: u8) {
        let n = (x1 - x0).abs().max((y1 - y0).abs()).ceil().max(1.0) as i32;
        for k in 0..=n {
            let t = k as f32 / n as f32;
            let (x, y) = ((x0 + t * (x1 - x0)) as i32, (y0 + t * (y1 - y0)) as i32);
            self.rect(
                x - width / 2,
                y - width / 2,
                x - width / 2 + width,
                y - width / 2 + width,
                c,
            );
        }
    }

    /// Fill the rectangle [x0, x1) x [y0, y1) (clipped).
    pub fn rect(&mut self, x0: i32, y0: i32, x1: i32, y1: i32, c: u8) {
        for y in y0..y1 {
            for x in x0..x1 {
                self.set(x, y, c);
            }
        }
    }

    /// World point to pixel.
    fn to_px(&self, p: V2) -> (f32, f32) {
        let s = VIEW as f32 / (2.0 * EXTENT);
        ((p.x + EXTENT) * s, HEADER as f32 + (EXTENT - p.y) * s)
    }

    fn world_len(&self, r: f32) -> f32 {
        r * VIEW as f32 / (2.0 * EXTENT)
    }

    fn disc(&mut self, p: V2, r: f32, c: u8) {
        let (cx, cy) = self.to_px(p);
        let rp = self.world_len(r).max(1.0);
        let (x0, x1) = ((cx - rp).floor() as i32, (cx + rp).ceil() as i32);
        let (y0, y1) = ((cy - rp).floor() as i32, (cy + rp).ceil() as i32);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (dx, dy) = (x as f32 + 0.5 - cx, y as f32 + 0.5 - cy);
                if dx * dx + dy * dy <= rp * rp {
                    self.set(x, y, c);
                }
            }
        }
    }

    fn ring(&mut self, p: V2, r: f32, width: f32, c: u8) {
        let (cx, cy) = self.to_px(p);
        let rp = self.world_len(r);
        let (x0, x1) = ((cx - rp - width).floor() as i32, (cx + rp + width).ceil() as i32);
        let (y0, y1) = ((cy - rp - width).floor() as i32, (cy + rp + width).ceil() as i32);
        for y in y0..=y1 {
            for x in x0..=x1 {
                let (dx, dy) = (x as f32 + 0.5 - cx, y as f32 + 0.5 - cy);
                let d = (dx * dx + dy * dy).sqrt();
                if (d - rp).abs() <= width * 0.5 {
                    self.set(x, y, c);
                }
            }
        }
    }

    fn cross(&mut self, p: V2, r: f32, c: u8) {
        let (cx, cy) = self.to_px(p);
        let rp = self.world_len(r) as i32;
        for d in -rp..=rp {
            for t in 0..2 {
                self.set(cx as i32 + d + t, cy as i32 + d, c);
                self.set(cx as i32 + d + t, cy as i32 - d, c);
            }
        }
    }

    /// Text in the 3x5 font, `scale` pixels per font pixel, top-left at (x, y).
    pub fn text(&mut self, x: i32, y: i32, s: &str, scale: i32, c: u8) {
        for (n, ch) in s.chars().enumerate() {
            let g = glyph(ch);
            let ox = x + n as i32 * 4 * scale;
            for (row, bits) in g.iter().enumerate() {
                for col in 0..3 {
                    if bits & (4 >> col) != 0 {
                        let (px, py) = (ox + col * scale, y + row as i32 * scale);
                        self.rect(px, py, px + scale, py + scale, c);
                    }
                }
            }
        }
    }
}

fn draw(c: &mut Canvas, s: &Scene, sim: &SimConfig, label: &str, rt: f32) {
    c.px.fill(BG);
    let (a0x, a0y) = c.to_px(V2::new(-1.0, 1.0));
    let (a1x, a1y) = c.to_px(V2::new(1.0, -1.0));
    c.rect(a0x as i32 - 1, a0y as i32 - 1, a1x as i32 + 1, a1y as i32 + 1, BORDER);
    c.rect(a0x as i32, a0y as i32, a1x as i32, a1y as i32, FLOOR);
    let vip = s.vip();
    c.ring(vip, sim.threat_range, 1.0, RANGE);
    for &l in &s.layout.landmarks {
        let (x, y) = c.to_px(l);
        c.rect(x as i32 - 2, y as i32 - 2, x as i32 + 3, y as i32 + 3, LANDMARK);
    }
    for &w in &s.layout.walls {
        c.disc(w, WALL_RADIUS, WALL);
    }
    for &r in &s.layout.rope {
        c.disc(r, ROPE_RADIUS, ROPE);
    }
    c.cross(s.vip_goal, 0.04, GOAL);
    for (b, &p) in s.bystander_pos().iter().enumerate() {
        let chance = p_attack(p.distance(vip), sim.threat_range);
        let shade = (chance * (RAMP_LEN - 1) as f32).round() as u8;
        c.disc(p, s.radius[s.bystander(b)], RAMP + shade);
        if chance > 0.0 && covered(sim.cover, p, vip, s.guard_pos()) {
            c.ring(p, s.radius[s.bystander(b)] + 0.015, 2.0, COVER);
        }
        if s.walkers[b].unruly {
            c.ring(p, s.radius[s.bystander(b)] + 0.03, 1.0, UNRULY);
        }
    }
    for (g, &p) in s.guard_pos().iter().enumerate() {
        c.disc(p, s.radius[s.guard(g)], GUARD);
    }
    c.disc(vip, s.radius[VIP], VIP_C);
    // Header: label, step, RT_t as text and as a bar.
    let head = format!("{label}  T {:3}  RT {rt:.3}", s.t);
    c.text(6, 4, &head, 2, TEXT);
    let bar_w = ((VIEW - 12) as f32 * rt.clamp(0.0, 1.0)) as i32;
    c.rect(6, 18, 6 + (VIEW as i32 - 12), 24, FLOOR);
    c.rect(6, 18, 6 + bar_w, 24, BAR);
}

/// One frame of `scene` as [`render_episode`] draws it (header `label`, step, `rt`), as RGB
/// bytes, row-major: `(height, width, pixels)`. What Python's `render_mode="rgb_array"`
/// returns, so its frames are the GIF's.
pub fn frame_rgb(scene: &Scene, sim: &SimConfig, label: &str, rt: f32) -> (usize, usize, Vec<u8>) {
    let mut c = Canvas::new(VIEW, VIEW + HEADER);
    draw(&mut c, scene, sim, label, rt);
    let pal = palette();
    let mut rgb = Vec::with_capacity(c.px.len() * 3);
    for &i in &c.px {
        rgb.extend_from_slice(&pal[i as usize * 3..i as usize * 3 + 3]);
    }
    (c.h, c.w, rgb)
}

/// Summary of a rendered episode.
#[derive(Debug, Clone, Copy)]
pub struct RenderSummary {
    /// Frames written.
    pub frames: usize,
    /// Steps simulated.
    pub steps: u32,
    /// mean_t RT_t of the episode.
    pub avg_rt: f32,
}

/// One env set to play episode 0 of `seed` (and no other), with its action buffer.
fn one_episode(
    scenario: usize,
    with_guards: bool,
    onehot: bool,
    seed: u64,
    sim: &SimConfig,
) -> (VecEnv, Vec<f32>) {
    let cfg = VecEnvConfig { scenario, num_envs: 1, with_guards, onehot, sim: sim.clone() };
    let mut envs = VecEnv::new(&cfg);
    envs.reset(seed, Some(1));
    let actions = vec![0.0; envs.n_guards() * ACT_DIM];
    (envs, actions)
}

/// Render episode 0 of `seed` of scenario `scenario` under `controller` as an animated GIF,
/// one frame every `every` steps (100 ms per frame). `onehot` appends the scenario one-hot
/// to the observations (what a MAUPG policy takes).
#[allow(clippy::too_many_arguments)]
pub fn render_episode(
    scenario: usize,
    controller: &mut dyn Controller,
    with_guards: bool,
    onehot: bool,
    label: &str,
    seed: u64,
    sim: &SimConfig,
    every: u32,
    out: impl Write,
) -> Result<RenderSummary, gif::EncodingError> {
    let (mut envs, mut actions) = one_episode(scenario, with_guards, onehot, seed, sim);
    let mut canvas = Canvas::new(VIEW, VIEW + HEADER);
    let mut enc = gif::Encoder::new(out, VIEW as u16, (VIEW + HEADER) as u16, &palette())?;
    enc.set_repeat(gif::Repeat::Infinite)?;
    let mut frames = 0;
    let mut write = |c: &Canvas, enc: &mut gif::Encoder<_>| -> Result<(), gif::EncodingError> {
        let mut f = gif::Frame::from_indexed_pixels(c.w as u16, c.h as u16, c.px.clone(), None);
        f.delay = 10;
        frames += 1;
        enc.write_frame(&f)
    };
    draw(&mut canvas, &envs.envs()[0].scene, sim, label, envs.envs()[0].threat().residual);
    write(&canvas, &mut enc)?;
    loop {
        controller.act(&envs, &mut actions);
        let out = envs.step(&actions);
        if let Some(st) = out.finished.first().copied() {
            // The env has been reset: the last frame shows the final RT bar on the reset
            // scene would be misleading, so stop on the statistics instead.
            return Ok(RenderSummary { frames, steps: st.len, avg_rt: st.avg_rt });
        }
        let rt = out.rt[0];
        let env = &envs.envs()[0];
        if env.scene.t.is_multiple_of(every.max(1)) {
            draw(&mut canvas, &env.scene, sim, label, rt);
            write(&canvas, &mut enc)?;
        }
    }
}

/// Frames of episode 0 of `seed` at each of the steps `at` (ascending), drawn as
/// [`render_episode`] draws them (the header shows the step and RT_t). An episode that ends
/// before a step gives its last frame for it.
#[allow(clippy::too_many_arguments)]
pub fn snapshots(
    scenario: usize,
    controller: &mut dyn Controller,
    with_guards: bool,
    onehot: bool,
    label: &str,
    seed: u64,
    sim: &SimConfig,
    at: &[u32],
) -> Vec<Canvas> {
    let (mut envs, mut actions) = one_episode(scenario, with_guards, onehot, seed, sim);
    let mut out = Vec::with_capacity(at.len());
    let mut last = Canvas::new(VIEW, VIEW + HEADER);
    let shot = |c: &mut Canvas, envs: &VecEnv, rt: f32| {
        draw(c, &envs.envs()[0].scene, sim, label, rt);
    };
    shot(&mut last, &envs, envs.envs()[0].threat().residual);
    let mut t = 0u32;
    for &step in at {
        while t < step {
            controller.act(&envs, &mut actions);
            let o = envs.step(&actions);
            if !o.finished.is_empty() {
                t = u32::MAX;
                break;
            }
            t += 1;
            if t == step {
                let rt = o.rt[0];
                shot(&mut last, &envs, rt);
            }
        }
        out.push(last.clone());
    }
    out
}
