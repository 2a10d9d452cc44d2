//! Level 0's map from a sampled Level 1 spline to a MAVLink mission: first
//! a NAV_WAYPOINT with a short hold at the plan's start point (take-off and
//! gusts leave a vehicle up to a metre from where it was planned from, most
//! of ε before it has moved), then a NAV_DELAY (absolute form) that waits
//! there for the fleet's shared start, a whole UTC second (plan time 0; see
//! [`super::sync`]), then one
//! NAV_WAYPOINT per sample (ENU → geodetic through [`crate::geo`]), a
//! MAV_CMD_DO_CHANGE_SPEED before each leg whose planned speed differs from
//! the last one sent, NAV_LOITER_TIME where the plan rests (a hold; after a
//! stop NAV_WAYPOINT at the rest point, and covering the samples within the
//! acceptance radius of it), and a final NAV_LAND at the terminal.
//!
//! Missions are built from a [`CertifiedPlan`] only ([`FlightSamples::of`]):
//! an uncertified plan cannot be flown.
//!
//! Pure: depends on [`crate::geo`], [`crate::hierarchy::sample`],
//! [`crate::planner`] (the certified plan) and [`crate::mission`]; no I/O.

use crate::config::Config;
use crate::geo::{Enu, LocalFrame};
use crate::hierarchy::sample::{self, EnuSample};
use crate::mission::{
    CMD_DO_CHANGE_SPEED, CMD_NAV_LAND, CMD_NAV_WAYPOINT, FRAME_GLOBAL_RELATIVE_ALT, Mission,
    MissionItem,
};
use crate::planner::CertifiedPlan;

use super::BridgeError;

/// MAV_CMD_NAV_LOITER_TIME.
pub const CMD_NAV_LOITER_TIME: u16 = 19;
/// MAV_CMD_NAV_DELAY.
pub const CMD_NAV_DELAY: u16 = 93;
/// MAV_FRAME_MISSION, for do-commands.
const FRAME_MISSION: u8 = 2;
/// Hold time at the start point (vehicle seconds) before the NAV_DELAY:
/// the vehicle settles on the point itself, so the delay holds it there
/// rather than wherever it was when it came within the acceptance radius.
pub const START_HOLD_S: f32 = 1.0;
/// A leg shorter than this (metres) and slower than [`REST_MPS`] is a
/// rest, not a move: flown as a hold.
pub const REST_M: f64 = 0.002;
/// The speed under which a short leg is a rest, m/s. With dense samples
/// (many per step) every leg is short, and the length alone made a whole
/// flight a "rest": the mission went straight to the land point.
pub const REST_MPS: f64 = 0.004;
/// Speeds closer than this (m/s) are not worth a new DO_CHANGE_SPEED.
const SPEED_TOL_MPS: f64 = 1e-3;

/// How the mission is flown: altitude above home and acceptance radius.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissionPolicy {
    pub alt_rel_m: f64,
    pub accept_radius_m: f64,
}

/// MAV_CMD_NAV_DELAY in its absolute form: param1 = -1, param2/3/4 = the
/// UTC hour, minute and second of `utc_ms` (ms since the Unix epoch; the
/// milliseconds are dropped: ArduPilot waits for a whole second). The
/// vehicle holds where it is until then.
pub fn nav_delay_until_utc(utc_ms: u64) -> MissionItem {
    let [h, m, s] = super::sync::utc_time_of_day(utc_ms);
    MissionItem {
        command: CMD_NAV_DELAY,
        frame: FRAME_MISSION,
        params: [-1.0, f32::from(h), f32::from(m), f32::from(s)],
        x: 0.0,
        y: 0.0,
        z: 0.0,
        autocontinue: true,
    }
}

/// Per sample, the rest point it belongs to: samples of a rest (legs
/// shorter than [`REST_M`]) and the samples around it, on either side,
/// that stay within `radius_m` of it. The mission's start is not a rest:
/// the vehicle waits there in the NAV_DELAY until the shared start.
fn slow_near_rests(samples: &[EnuSample], radius_m: f64) -> Vec<Option<[f64; 2]>> {
    let n = samples.len();
    let mut out = vec![None; n];
    let d = |i: usize, j: usize| {
        let (a, b) = (samples[i].enu_m, samples[j].enu_m);
        (a[0] - b[0]).hypot(a[1] - b[1])
    };
    for i in 0..n.saturating_sub(1) {
        let dt = samples[i + 1].t_s - samples[i].t_s;
        let moving = d(i, i + 1) >= REST_M || d(i, i + 1) >= REST_MPS * dt;
        if moving {
            continue;
        }
        let p = samples[i].enu_m;
        out[i] = Some(p);
        out[i + 1] = Some(p);
        let mut j = i;
        while j > 1 && out[j - 1].is_none() && d(j - 1, i) < radius_m {
            j -= 1;
            out[j] = Some(p);
        }
        let mut k = i + 1;
        while k + 1 < n && d(k + 1, i) < radius_m {
            k += 1;
            out[k] = Some(p);
        }
    }
    out
}

/// A certified plan sampled for Level 0: each planned vehicle's timed
/// points, every vehicle's mission checked to follow its spline within ε.
/// Only made from a [`CertifiedPlan`].
#[derive(Debug, Clone)]
pub struct FlightSamples {
    vehicles: Vec<(u8, Vec<EnuSample>)>,
}

impl FlightSamples {
    /// Samples every spline of `plan` (`spline.samples_per_step`) and
    /// checks that its mission under `policy` follows it within ε; the
    /// inner error names the first vehicle whose mission does not. A plan
    /// naming an identity wider than a MAVLink sysid is refused.
    pub fn of(
        plan: &CertifiedPlan,
        cfg: &Config,
        frame: &LocalFrame,
        policy: MissionPolicy,
    ) -> Result<Result<FlightSamples, MissionDeviation>, BridgeError> {
        let tol_m = cfg.safety.epsilon_cells * cfg.grid.cell_m;
        let mut vehicles = Vec::new();
        for (sysid, spline) in plan.mavlink_splines()? {
            let samples = sample::sample(
                spline,
                cfg.spline.samples_per_step,
                cfg.grid.cell_m,
                cfg.grid.step_s,
            )?;
            let m = mission_from_samples(&samples, frame, policy, None);
            if let Err(e) = check_follows(sysid, &m, &samples, frame, tol_m) {
                return Ok(Err(e));
            }
            vehicles.push((sysid, samples));
        }
        Ok(Ok(FlightSamples { vehicles }))
    }

    /// The vehicles, in the plan's order.
    pub fn sysids(&self) -> Vec<u8> {
        self.vehicles.iter().map(|v| v.0).collect()
    }

    /// Every vehicle's mission, waiting for `start_utc_ms` if given.
    pub fn missions(
        &self,
        frame: &LocalFrame,
        policy: MissionPolicy,
        start_utc_ms: Option<u64>,
    ) -> Vec<(u8, Mission)> {
        self.vehicles
            .iter()
            .map(|(sysid, samples)| {
                let m = mission_from_samples(samples, frame, policy, start_utc_ms);
                (*sysid, m)
            })
            .collect()
    }
}

/// The mission of one vehicle from its samples: to the first sample (the
/// plan's start) and hold there, wait for the shared start `start_utc_ms`
/// (a whole UTC second) if one is given, then fly the samples. Without a
/// start (setpoint mode, where the bridge is the clock) it is the on-board
/// record of the plan and the fallback flown from any of its items.
pub(crate) fn mission_from_samples(
    samples: &[EnuSample],
    frame: &LocalFrame,
    policy: MissionPolicy,
    start_utc_ms: Option<u64>,
) -> Mission {
    let mut items = Vec::with_capacity(2 * samples.len() + 3);
    let alt = policy.alt_rel_m as f32;
    let point = |enu_m: [f64; 2]| {
        let g = frame.to_geo(Enu {
            east_m: enu_m[0],
            north_m: enu_m[1],
            up_m: 0.0,
        });
        (g.lat_deg, g.lon_deg)
    };
    let nav = |command: u16, p1: f32, p2: f32, (lat, lon): (f64, f64)| MissionItem {
        command,
        frame: FRAME_GLOBAL_RELATIVE_ALT,
        params: [p1, p2, 0.0, f32::NAN],
        x: lat,
        y: lon,
        z: alt,
        autocontinue: true,
    };
    if let Some(start) = samples.first() {
        items.push(nav(
            CMD_NAV_WAYPOINT,
            START_HOLD_S,
            policy.accept_radius_m as f32,
            point(start.enu_m),
        ));
    }
    if let Some(t) = start_utc_ms {
        items.push(nav_delay_until_utc(t));
    }
    let mut last_speed: Option<f64> = None;
    let mut rest_s = 0.0;
    let mut here = samples.first().map(|s| s.enu_m);
    let slow = slow_near_rests(samples, policy.accept_radius_m);
    for (i, w) in samples.windows(2).enumerate() {
        let (a, b) = (w[0], w[1]);
        if let Some(p) = slow[i].zip(slow[i + 1]).map(|(p, _)| p) {
            // At, or within the acceptance radius of, a rest: one stop at
            // the rest point (a waypoint, so it is reached within the radius
            // like the others), then a loiter for as long as the plan is
            // there. Waypoints that close would count as reached at once and
            // send the vehicle on before the plan leaves.
            if rest_s == 0.0 && here != Some(p) {
                items.push(nav(
                    CMD_NAV_WAYPOINT,
                    0.0,
                    policy.accept_radius_m as f32,
                    point(p),
                ));
                here = Some(p);
            }
            rest_s += b.t_s - a.t_s;
            continue;
        }
        if rest_s > 0.0 {
            if let Some(p) = here {
                // ArduPilot refuses NaN in any param but a waypoint's or
                // landing's yaw (MAV_MISSION_INVALID_PARAM4): exit on the
                // centre line (param4 = 0).
                let mut loiter = nav(CMD_NAV_LOITER_TIME, rest_s as f32, 0.0, point(p));
                loiter.params[3] = 0.0;
                items.push(loiter);
            }
            rest_s = 0.0;
        }
        let speed = b.leg_speed_mps;
        if last_speed.is_none_or(|s| (s - speed).abs() > SPEED_TOL_MPS) {
            items.push(MissionItem {
                command: CMD_DO_CHANGE_SPEED,
                frame: FRAME_MISSION,
                // param1 1 = ground speed; param3 -1 = throttle unchanged.
                params: [1.0, speed as f32, -1.0, 0.0],
                x: 0.0,
                y: 0.0,
                z: 0.0,
                autocontinue: true,
            });
            last_speed = Some(speed);
        }
        items.push(nav(
            CMD_NAV_WAYPOINT,
            0.0,
            policy.accept_radius_m as f32,
            point(b.enu_m),
        ));
        here = Some(b.enu_m);
    }
    items.push(nav(CMD_NAV_LAND, 0.0, 0.0, point([0.0, 0.0])));
    Mission { home: None, items }
}

/// A built mission whose flown path leaves its spline.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "vehicle {sysid}: its mission passes {deviation_m:.3} m from the planned position at t = {t_s:.3} s, \
     more than ε = {tol_m:.3} m: the mission does not follow the plan"
)]
pub struct MissionDeviation {
    pub sysid: u8,
    pub t_s: f64,
    pub deviation_m: f64,
    pub tol_m: f64,
}

impl crate::exit::Coded for MissionDeviation {
    fn exit_code(&self) -> u8 {
        crate::exit::UNSAFE
    }
}

/// Segments ahead of the last matched one searched for the next sample.
const FOLLOW_WINDOW: usize = 64;

/// The largest distance (metres) from a sample to the path the mission
/// flies — the polyline through its navigation items (waypoints, loiters,
/// the landing) in order — and that sample's time. Samples are matched to
/// segments in order, never to one far behind or ahead.
pub fn deviation(mission: &Mission, samples: &[EnuSample], frame: &LocalFrame) -> (f64, f64) {
    let path: Vec<[f64; 2]> = mission
        .items
        .iter()
        .filter(|it| {
            matches!(
                it.command,
                CMD_NAV_WAYPOINT | CMD_NAV_LOITER_TIME | CMD_NAV_LAND
            )
        })
        .map(|it| frame.horizontal_enu_m(it.x, it.y))
        .collect();
    let seg = |k: usize, p: [f64; 2]| -> f64 {
        let a = path[k];
        let b = path.get(k + 1).copied().unwrap_or(a);
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let l2 = dx * dx + dy * dy;
        let f = if l2 > 0.0 {
            (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        (p[0] - a[0] - f * dx).hypot(p[1] - a[1] - f * dy)
    };
    let mut worst = (0.0, samples.first().map_or(0.0, |s| s.t_s));
    if path.is_empty() {
        return samples.first().map_or(worst, |s| (f64::INFINITY, s.t_s));
    }
    let mut j = 0;
    for s in samples {
        let (mut best, mut at) = (f64::INFINITY, j);
        for k in j..(j + FOLLOW_WINDOW).min(path.len()) {
            let d = seg(k, s.enu_m);
            if d < best {
                (best, at) = (d, k);
            }
        }
        j = at;
        if best > worst.0 {
            worst = (best, s.t_s);
        }
    }
    worst
}

/// Refuses a mission that does not follow its samples within `tol_m`.
pub fn check_follows(
    sysid: u8,
    mission: &Mission,
    samples: &[EnuSample],
    frame: &LocalFrame,
    tol_m: f64,
) -> Result<(), MissionDeviation> {
    let (deviation_m, t_s) = deviation(mission, samples, frame);
    if deviation_m <= tol_m {
        Ok(())
    } else {
        Err(MissionDeviation {
            sysid,
            t_s,
            deviation_m,
            tol_m,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geo::Geo;

    fn frame() -> LocalFrame {
        LocalFrame::new(Geo {
            lat_deg: 47.4,
            lon_deg: 8.5,
            alt_m: 488.0,
        })
        .unwrap()
    }

    fn s(t_s: f64, e: f64, n: f64, v: f64) -> EnuSample {
        EnuSample {
            t_s,
            enu_m: [e, n],
            leg_speed_mps: v,
        }
    }

    /// 2026-12-15 04:30:16 UTC.
    const START_MS: u64 = 1_797_309_016_000;

    const POLICY: MissionPolicy = MissionPolicy {
        alt_rel_m: 20.0,
        accept_radius_m: 0.5,
    };

    /// Dense samples (1 mm legs at 0.1 m/s) along an L from (5, 5) to
    /// (5, 0) to the terminal: every leg is under REST_M, and they used to
    /// all count as rests, the mission flying straight from the start to
    /// the land point, 3.5 m off the plan. They are moves, and the mission
    /// follows the samples; one with the corner cut out is refused.
    #[test]
    fn dense_samples_are_moves_and_the_mission_follows_them() {
        let pos = |k: usize| {
            let d = k as f64 * 1e-3;
            if d <= 5.0 {
                [5.0, 5.0 - d]
            } else {
                [5.0 - (d - 5.0), 0.0]
            }
        };
        let samples: Vec<EnuSample> = (0..=10_000)
            .map(|k| {
                let p = pos(k);
                s(k as f64 * 0.01, p[0], p[1], if k == 0 { 0.0 } else { 0.1 })
            })
            .collect();
        let f = frame();
        let m = mission_from_samples(&samples, &f, POLICY, None);
        check_follows(3, &m, &samples, &f, 1.0).unwrap();
        assert!(
            !m.items.iter().any(|i| i.command == CMD_NAV_LOITER_TIME),
            "no rests in a steady flight"
        );
        let cut = Mission {
            home: None,
            items: vec![m.items[0], m.items[m.items.len() - 1]],
        };
        let e = check_follows(3, &cut, &samples, &f, 1.0).unwrap_err();
        assert!((e.deviation_m - 5.0 / 2f64.sqrt()).abs() < 0.01, "{e}");
        assert!(
            e.to_string()
                .starts_with("vehicle 3: its mission passes 3.536 m"),
            "{e}"
        );
    }

    #[test]
    fn legs_get_speeds_rests_become_loiter_and_it_ends_landing_at_the_terminal() {
        let samples = [
            s(0.0, 20.0, 0.0, 0.0),
            s(1.0, 15.0, 0.0, 5.0),
            s(2.0, 10.0, 0.0, 5.0),
            s(3.0, 10.0, 0.0, 0.0), // rest 2 s
            s(4.0, 10.0, 0.0, 0.0),
            s(6.0, 0.0, 0.0, 5.0),
        ];
        let mut m = mission_from_samples(&samples, &frame(), POLICY, Some(START_MS));
        // First to the start point, held there…
        let start = m.items.remove(0);
        assert_eq!(start.command, CMD_NAV_WAYPOINT);
        assert_eq!(start.params[0], START_HOLD_S);
        let back = frame().horizontal_enu_m(start.x, start.y);
        assert!(
            (back[0] - 20.0).abs() < 1e-6 && back[1].abs() < 1e-6,
            "{back:?}"
        );
        // …then it waits for the shared start: NAV_DELAY until 04:30:16 UTC.
        let delay = m.items.remove(0);
        assert_eq!(delay.command, CMD_NAV_DELAY);
        assert_eq!(delay.params, [-1.0, 4.0, 30.0, 16.0]);
        let cmds: Vec<u16> = m.items.iter().map(|i| i.command).collect();
        assert_eq!(
            cmds,
            [
                CMD_DO_CHANGE_SPEED,
                CMD_NAV_WAYPOINT,
                CMD_NAV_WAYPOINT,
                CMD_NAV_LOITER_TIME,
                CMD_NAV_WAYPOINT,
                CMD_NAV_LAND
            ]
        );
        assert_eq!(m.items[0].params[1], 5.0);
        assert_eq!(m.items[3].params[0], 2.0);
        // ArduPilot NACKs NaN in any param but a waypoint's or landing's yaw.
        for it in &m.items {
            let nan_ok = [CMD_NAV_WAYPOINT, CMD_NAV_LAND].contains(&it.command);
            for (i, p) in it.params.iter().enumerate() {
                assert!(!p.is_nan() || (i == 3 && nan_ok), "{it:?}");
            }
        }
        assert_eq!(m.items[1].params[1], 0.5);
        // Geodetic points map back to the sampled ENU metres.
        let f = frame();
        let back = f.horizontal_enu_m(m.items[2].x, m.items[2].y);
        assert!(
            (back[0] - 10.0).abs() < 1e-6 && back[1].abs() < 1e-6,
            "{back:?}"
        );
        let land = f.horizontal_enu_m(m.items[5].x, m.items[5].y);
        assert!(land[0].abs() < 1e-6 && land[1].abs() < 1e-6);
        assert!(
            m.items
                .iter()
                .all(|i| i.command == CMD_DO_CHANGE_SPEED || i.z == 20.0)
        );
        // Sub-second start times keep their whole second.
        assert_eq!(
            nav_delay_until_utc(START_MS + 999).params,
            [-1.0, 4.0, 30.0, 16.0]
        );
    }

    #[test]
    fn samples_within_the_radius_of_a_rest_become_one_stop_and_the_loiter() {
        // West to a rest at (10, 0) and on north, slowing down and speeding
        // up around it: the 0.2 m and 0.3 m samples next to the rest would
        // be reached at once (radius 0.5 m).
        let samples = [
            s(0.0, 12.0, 0.0, 0.0),
            s(1.0, 10.2, 0.0, 1.8),
            s(2.0, 10.0, 0.0, 0.2),
            s(3.0, 10.0, 0.0, 0.0),
            s(4.0, 10.0, 0.3, 0.3),
            s(5.0, 10.0, 2.0, 1.7),
        ];
        let m = mission_from_samples(&samples, &frame(), POLICY, Some(START_MS));
        let cmds: Vec<u16> = m.items[2..].iter().map(|i| i.command).collect();
        assert_eq!(
            cmds,
            [
                CMD_DO_CHANGE_SPEED,
                CMD_NAV_WAYPOINT,    // (10.2, 0), where the leg ends
                CMD_NAV_WAYPOINT,    // the stop at the rest point
                CMD_NAV_LOITER_TIME, // no waypoint at (10, 0.3)
                CMD_DO_CHANGE_SPEED,
                CMD_NAV_WAYPOINT,
                CMD_NAV_LAND
            ],
            "{:?}",
            m.items
        );
        let f = frame();
        let stop = f.horizontal_enu_m(m.items[4].x, m.items[4].y);
        assert!(
            (stop[0] - 10.0).abs() < 1e-6 && stop[1].abs() < 1e-6,
            "{stop:?}"
        );
        // The loiter lasts while the plan is within the radius: t = 1..4.
        assert_eq!(m.items[5].params[0], 3.0);
        assert_eq!(m.items[6].params[1], 1.7);
    }

    #[test]
    fn a_new_speed_item_only_when_the_speed_changes() {
        let samples = [
            s(0.0, 0.0, 30.0, 0.0),
            s(1.0, 0.0, 28.0, 2.0),
            s(2.0, 0.0, 24.0, 4.0),
            s(3.0, 0.0, 20.0, 4.0),
        ];
        let m = mission_from_samples(&samples, &frame(), POLICY, Some(START_MS));
        let speeds: Vec<f32> = m
            .items
            .iter()
            .filter(|i| i.command == CMD_DO_CHANGE_SPEED)
            .map(|i| i.params[1])
            .collect();
        assert_eq!(speeds, [2.0, 4.0]);
    }
}
