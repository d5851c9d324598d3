//! The side-view filmstrip of episode files (the paper's Fig. 1): stick-figure frames drawn
//! from each file's own poses by dt-sim's forward kinematics.

use std::fmt::Write;
use std::path::PathBuf;

use dt_expert::{read_poses, Pose};
use dt_sim::{Legs, RobotModel};

use crate::error::{bail, Context};
use crate::plot::escape;

const FRAME_W: f64 = 120.0;
const FRAME_H: f64 = 110.0;
const LABEL_W: f64 = 70.0;
/// Pixels per metre.
const SCALE: f64 = 600.0;

/// Side view (x forward, z up) of the body and the four legs at `pose`: lines in metres,
/// relative to the base position, by dt-sim's forward kinematics through the URDF.
fn stick(model: &RobotModel, legs: &Legs, pose: &Pose) -> Vec<[(f64, f64); 2]> {
    let angles = pose.joints.map(|q| q as f32);
    let points = legs.points(
        model,
        [0.0; 3],
        pose.base_orientation.map(|q| q as f32),
        &angles,
    );
    let side = |p: [f32; 3]| (p[0] as f64, p[2] as f64);
    // Body: front shoulders to back shoulders (LF, RF are 0, 1; RB, LB are 2, 3).
    let mut lines = vec![[side(points[0].shoulder), side(points[3].shoulder)]];
    for leg in &points {
        lines.push([side(leg.shoulder), side(leg.knee)]);
        lines.push([side(leg.knee), side(leg.toe)]);
    }
    lines
}

/// The filmstrip SVG of `(label, episode file)` rows.
pub fn filmstrip(
    rows: &[(String, PathBuf)],
    frames: usize,
    start: f64,
    every: f64,
) -> crate::Result<String> {
    let model = RobotModel::bittle();
    let legs = Legs::of(&model)?;
    let width = LABEL_W + FRAME_W * frames as f64;
    let height = 30.0 + FRAME_H * rows.len() as f64;
    let mut out = String::new();
    let _ = writeln!(
        out,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" viewBox="0 0 {width} {height}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(
        out,
        r#"<rect width="{width}" height="{height}" fill="white"/>"#
    );
    for (r, (label, path)) in rows.iter().enumerate() {
        let name = path.display().to_string();
        let bytes = std::fs::read(path).with_context(|| format!("{name}: cannot read"))?;
        let poses = read_poses(&bytes, &name)?;
        if poses.is_empty() {
            bail!("{name}: the episode has no poses to draw");
        }
        let dt = 0.02;
        let y0 = 30.0 + FRAME_H * r as f64;
        let _ = writeln!(
            out,
            r#"<text x="6" y="{:.1}">{}</text>"#,
            y0 + FRAME_H / 2.0,
            escape(label)
        );
        for f in 0..frames {
            let t = start + every * f as f64;
            let i = ((t / dt).round() as usize).min(poses.len() - 1);
            let pose = &poses[i];
            let x0 = LABEL_W + FRAME_W * f as f64;
            let (cx, ground) = (x0 + FRAME_W / 2.0, y0 + FRAME_H - 12.0);
            let _ = writeln!(
                out,
                r##"<line x1="{:.1}" y1="{ground:.1}" x2="{:.1}" y2="{ground:.1}" stroke="#999"/><text x="{cx:.1}" y="{:.1}" text-anchor="middle" font-size="10" fill="#666">{:.2} s</text>"##,
                x0 + 4.0,
                x0 + FRAME_W - 4.0,
                y0 + 12.0,
                i as f64 * dt
            );
            let bz = pose.base_position[2];
            for [(ax, az), (bx, bzz)] in stick(&model, &legs, pose) {
                let px = |x: f64| cx + SCALE * x;
                let pz = |z: f64| ground - SCALE * (bz + z);
                let _ = writeln!(
                    out,
                    r##"<line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="#08519c" stroke-width="2.5" stroke-linecap="round"/>"##,
                    px(ax),
                    pz(az),
                    px(bx),
                    pz(bzz)
                );
            }
        }
    }
    let _ = writeln!(
        out,
        r#"<text x="6" y="18" font-size="13">Side view, forward to the right; frames every {every} s from {start} s</text>"#
    );
    out.push_str("</svg>\n");
    Ok(out)
}

/// The pipeline's filmstrip: one row per `(label, file)`.
pub fn filmstrip_of(rows: &[(String, PathBuf)]) -> crate::Result<String> {
    filmstrip(rows, 8, 2.0, 0.1)
}
