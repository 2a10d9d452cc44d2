//! Ground-truth files: the true time, position, velocity, mode and armed state
//! of every vehicle, as CSV (`.csv`) or a JSON array (any other extension).

use std::io::Write;
use std::path::Path;

use crate::vehicle::VehicleTruth;

/// The CSV header line.
pub const CSV_HEADER: &str = "time_s,sysid,east_m,north_m,up_m,ve_mps,vn_mps,vu_mps,lat_deg,lon_deg,alt_m,mode,armed,landed,mission_seq";

/// Writes `rows` to `path`, CSV if it ends in `.csv`, else JSON.
pub fn write(path: &Path, rows: &[VehicleTruth]) -> std::io::Result<()> {
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    if path
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("csv"))
    {
        write_csv(&mut f, rows)?;
    } else {
        serde_json::to_writer(&mut f, rows).map_err(std::io::Error::other)?;
        writeln!(f)?;
    }
    f.flush()
}

pub fn write_csv<W: Write>(w: &mut W, rows: &[VehicleTruth]) -> std::io::Result<()> {
    writeln!(w, "{CSV_HEADER}")?;
    for r in rows {
        csv_row(w, r)?;
    }
    Ok(())
}

fn csv_row<W: Write>(w: &mut W, r: &VehicleTruth) -> std::io::Result<()> {
    {
        let [e, n, u] = r.pos_enu_m;
        let [ve, vn, vu] = r.vel_enu_mps;
        writeln!(
            w,
            "{:.3},{},{e:.4},{n:.4},{u:.4},{ve:.4},{vn:.4},{vu:.4},{:.9},{:.9},{:.3},{},{},{},{}",
            r.time_s,
            r.sysid,
            r.lat_deg,
            r.lon_deg,
            r.alt_m,
            r.mode.name(),
            u8::from(r.armed),
            u8::from(r.landed),
            r.mission_seq
        )?;
    }
    Ok(())
}

/// A truth file written while the fleet runs (memory stays flat on long runs).
pub struct Sink {
    w: std::io::BufWriter<std::fs::File>,
    csv: bool,
    rows: u64,
}

impl Sink {
    /// Creates the file: CSV if `path` ends in `.csv`, else a JSON array.
    pub fn create(path: &Path) -> std::io::Result<Sink> {
        let mut w = std::io::BufWriter::new(std::fs::File::create(path)?);
        let csv = path
            .extension()
            .is_some_and(|e| e.eq_ignore_ascii_case("csv"));
        if csv {
            writeln!(w, "{CSV_HEADER}")?;
        } else {
            write!(w, "[")?;
        }
        Ok(Sink { w, csv, rows: 0 })
    }

    pub fn push(&mut self, r: &VehicleTruth) -> std::io::Result<()> {
        if self.csv {
            csv_row(&mut self.w, r)?;
        } else {
            if self.rows > 0 {
                write!(self.w, ",")?;
            }
            serde_json::to_writer(&mut self.w, r).map_err(std::io::Error::other)?;
        }
        self.rows += 1;
        Ok(())
    }

    /// Closes the JSON array and flushes.
    pub fn finish(mut self) -> std::io::Result<()> {
        if !self.csv {
            writeln!(self.w, "]")?;
        }
        self.w.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vehicle::Mode;

    fn row() -> VehicleTruth {
        VehicleTruth {
            sysid: 3,
            time_s: 1.5,
            pos_enu_m: [1.0, 2.0, 3.0],
            vel_enu_mps: [0.5, 0.0, -0.25],
            lat_deg: -35.0,
            lon_deg: 149.0,
            alt_m: 587.0,
            mode: Mode::Guided,
            armed: true,
            landed: false,
            mission_seq: 2,
        }
    }

    #[test]
    fn streaming_sink_writes_the_same_as_write() {
        let dir = std::env::temp_dir();
        for ext in ["csv", "json"] {
            let a = dir.join(format!("sitl-sink-a-{}.{ext}", std::process::id()));
            let b = dir.join(format!("sitl-sink-b-{}.{ext}", std::process::id()));
            let rows = [row(), row()];
            write(&a, &rows).unwrap();
            let mut s = Sink::create(&b).unwrap();
            rows.iter().for_each(|r| s.push(r).unwrap());
            s.finish().unwrap();
            let (ta, tb) = (
                std::fs::read_to_string(&a).unwrap(),
                std::fs::read_to_string(&b).unwrap(),
            );
            let _ = (std::fs::remove_file(&a), std::fs::remove_file(&b));
            assert_eq!(ta, tb, "{ext}");
        }
    }

    #[test]
    fn csv_and_json_carry_every_field() {
        let dir = std::env::temp_dir();
        let csv = dir.join(format!("sitl-truth-{}.csv", std::process::id()));
        let json = dir.join(format!("sitl-truth-{}.json", std::process::id()));
        write(&csv, &[row()]).unwrap();
        write(&json, &[row()]).unwrap();
        let c = std::fs::read_to_string(&csv).unwrap();
        let j: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
        let _ = (std::fs::remove_file(&csv), std::fs::remove_file(&json));
        assert_eq!(
            c.lines().nth(1).unwrap(),
            "1.500,3,1.0000,2.0000,3.0000,0.5000,0.0000,-0.2500,-35.000000000,149.000000000,587.000,GUIDED,1,0,2"
        );
        assert_eq!(j[0]["sysid"], 3);
        assert_eq!(j[0]["mode"], "Guided");
        assert_eq!(j[0]["pos_enu_m"][2], 3.0);
        assert_eq!(j[0]["armed"], true);
    }
}
