//! `QGC WPL 110` text missions (Mission Planner / QGroundControl / MAVProxy):
//! a header line, then one tab-separated line per item:
//! `seq current frame command p1 p2 p3 p4 x y z autocontinue`.
//! Row 0 is the home position, as those tools write it; the neutral model
//! keeps it apart ([`Mission::home`]).
//!
//! Depends on the parent's model only.

use super::{GeoPoint, Mission, MissionFileError, MissionItem};

const HEADER: &str = "QGC WPL 110";

/// Parses a WPL file.
pub fn parse(text: &str) -> Result<Mission, MissionFileError> {
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    match lines.next() {
        Some((_, l)) if l.trim() == HEADER => {}
        _ => {
            return Err(MissionFileError::Format {
                what: "WPL file".into(),
                detail: format!("first line must be {HEADER:?}"),
            });
        }
    }
    let mut home = None;
    let mut items = Vec::new();
    for (row, (lineno, line)) in lines.enumerate() {
        // Row 0 is home; row N is mission item N (`item_label`).
        let bad = |detail: String| MissionFileError::Format {
            what: if row == 0 {
                format!("WPL line {} (the home row)", lineno + 1)
            } else {
                format!("WPL line {}, {}", lineno + 1, super::item_label(row))
            },
            detail,
        };
        let f: Vec<&str> = line.split_whitespace().collect();
        if f.len() != 12 {
            return Err(bad(format!("expected 12 fields, got {}", f.len())));
        }
        let int = |i: usize, name: &str, max: u64| -> Result<u64, MissionFileError> {
            f[i].parse::<u64>()
                .ok()
                .filter(|v| *v <= max)
                .ok_or_else(|| bad(format!("{name} {:?} is not an integer in 0..={max}", f[i])))
        };
        let real = |i: usize, name: &str| -> Result<f64, MissionFileError> {
            f[i].parse::<f64>()
                .map_err(|_| bad(format!("{name} {:?} is not a number", f[i])))
        };
        let seq = int(0, "seq", u64::from(u16::MAX))?;
        if seq != row as u64 {
            return Err(bad(format!("seq {seq} out of order, expected {row}")));
        }
        let frame = int(2, "frame", u64::from(u8::MAX))? as u8;
        let command = int(3, "command", u64::from(u16::MAX))? as u16;
        let p: Vec<f64> = (4..8)
            .map(|i| real(i, &format!("param{}", i - 3)))
            .collect::<Result<_, _>>()?;
        let (x, y, z) = (real(8, "x")?, real(9, "y")?, real(10, "z")?);
        let autocontinue = int(11, "autocontinue", 1)? == 1;
        if row == 0 {
            home = Some(GeoPoint {
                lat_deg: x,
                lon_deg: y,
                alt_m: z,
            });
            continue;
        }
        items.push(MissionItem {
            command,
            frame,
            params: [p[0] as f32, p[1] as f32, p[2] as f32, p[3] as f32],
            x,
            y,
            z: z as f32,
            autocontinue,
        });
    }
    // A home of 0/0 is how tools write "unknown home".
    let home = home.filter(|h| h.lat_deg != 0.0 || h.lon_deg != 0.0);
    let m = Mission { home, items };
    m.validate()?;
    Ok(m)
}

/// Writes a WPL file; a missing home is written as 0/0/0.
pub fn write(m: &Mission) -> String {
    let mut out = String::from(HEADER);
    out.push('\n');
    let h = m.home.unwrap_or(GeoPoint {
        lat_deg: 0.0,
        lon_deg: 0.0,
        alt_m: 0.0,
    });
    out.push_str(&format!(
        "0\t1\t0\t16\t0\t0\t0\t0\t{:.8}\t{:.8}\t{:.6}\t1\n",
        h.lat_deg, h.lon_deg, h.alt_m
    ));
    for (i, it) in m.items.iter().enumerate() {
        let p = |v: f32| if v.is_nan() { 0.0 } else { v };
        out.push_str(&format!(
            "{}\t0\t{}\t{}\t{:.8}\t{:.8}\t{:.8}\t{:.8}\t{:.8}\t{:.8}\t{:.6}\t{}\n",
            i + 1,
            it.frame,
            it.command,
            p(it.params[0]),
            p(it.params[1]),
            p(it.params[2]),
            p(it.params[3]),
            if it.x.is_finite() { it.x } else { 0.0 },
            if it.y.is_finite() { it.y } else { 0.0 },
            p(it.z),
            u8::from(it.autocontinue)
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// As written by Mission Planner (values from an ArduCopter SITL plan).
    const MP: &str = "QGC WPL 110\n\
0\t1\t0\t16\t0\t0\t0\t0\t-35.363262\t149.165237\t584.090027\t1\n\
1\t0\t3\t22\t0.000000\t0.000000\t0.000000\t0.000000\t-35.361988\t149.163753\t20.000000\t1\n\
2\t0\t3\t16\t0.000000\t0.000000\t0.000000\t0.000000\t-35.358422\t149.163113\t20.000000\t1\n\
3\t0\t3\t21\t0.000000\t0.000000\t0.000000\t0.000000\t-35.363262\t149.165237\t0.000000\t1\n";

    #[test]
    fn reads_mission_planner_file_with_home_apart() {
        let m = parse(MP).unwrap();
        let home = m.home.unwrap();
        assert_eq!(home.lat_deg, -35.363262);
        assert_eq!(m.items.len(), 3);
        assert_eq!(m.items[0].command, 22);
        assert_eq!(m.items[2].command, 21);
        assert_eq!(m.items[1].wire_y(), 1_491_631_130);
    }

    #[test]
    fn write_then_parse_round_trips() {
        let m = parse(MP).unwrap();
        let back = parse(&write(&m)).unwrap();
        assert_eq!(back.home, m.home);
        for (a, b) in m.items.iter().zip(&back.items) {
            assert!(a.same_on_vehicle(b));
        }
        // And through .plan and back.
        let via_plan = super::super::plan::parse(&super::super::plan::write(&m)).unwrap();
        assert_eq!(via_plan.items.len(), 3);
    }

    #[test]
    fn errors_name_the_line_and_the_item_number() {
        let e = parse("QGC WPL 110\n0\t1\t0\t16\n").unwrap_err().to_string();
        assert!(
            e.contains("line 2 (the home row)") && e.contains("12 fields"),
            "{e}"
        );
        let e = parse(&MP.replace("\t22\t", "\tx\t"))
            .unwrap_err()
            .to_string();
        // Row 1 after home is mission item 1, as Mission::validate numbers it.
        assert!(
            e.contains("line 3, mission item 1 (counted from 1, home not counted)")
                && e.contains("command"),
            "{e}"
        );
        assert!(parse("QGC WPL 100\n").is_err());
        let swapped = MP.replacen("2\t0\t3\t16", "5\t0\t3\t16", 1);
        assert!(
            parse(&swapped)
                .unwrap_err()
                .to_string()
                .contains("out of order")
        );
    }
}
