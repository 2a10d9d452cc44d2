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
