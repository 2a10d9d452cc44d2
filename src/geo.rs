//! WGS84 geodetic coordinates ↔ the local ENU frame around the terminal.
//!
//! Exact conversions through ECEF (no flat-earth approximation), so they stay
//! accurate to well under a centimetre at 10 km and beyond. ENU: x = east,
//! y = north, z = up, origin at the terminal. Depends on nothing but std.

/// WGS84 semi-major axis (m).
pub const WGS84_A_M: f64 = 6_378_137.0;
/// WGS84 flattening.
pub const WGS84_F: f64 = 1.0 / 298.257_223_563;
const E2: f64 = WGS84_F * (2.0 - WGS84_F);

/// A geodetic point: latitude and longitude in degrees (WGS84), altitude in
/// metres above the ellipsoid (AMSL is used interchangeably at this scale:
/// the local frame only needs a consistent altitude reference).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geo {
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_m: f64,
}

/// A point in the local ENU frame, metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Enu {
    pub east_m: f64,
    pub north_m: f64,
    pub up_m: f64,
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GeoError {
    #[error("{what} latitude must be a finite number in [-90, 90] degrees, got {value}")]
    BadLatitude { what: String, value: f64 },
    #[error("{what} longitude must be a finite number in [-180, 360] degrees, got {value}")]
    BadLongitude { what: String, value: f64 },
    #[error("{what} altitude must be finite, got {value} m")]
    BadAltitude { what: String, value: f64 },
}

/// A position beyond the operating radius (`[safety] max_range_m`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "{what} is {} from the terminal, beyond the operating radius safety.max_range_m = {max_m} m",
    fmt_distance(*distance_m)
)]
pub struct OutOfRange {
    pub what: String,
    pub distance_m: f64,
    pub max_m: f64,
}

fn fmt_distance(d: f64) -> String {
    if d.is_finite() {
        format!("{d:.0} m")
    } else {
        "at no finite distance".into()
    }
}

/// Refuses a horizontal ENU position (metres) farther than `max_m` from the
/// terminal, or not finite.
pub fn check_range(what: &str, enu_m: [f64; 2], max_m: f64) -> Result<(), OutOfRange> {
    let d = enu_m[0].hypot(enu_m[1]);
    if d.is_finite() && d <= max_m {
        Ok(())
    } else {
        Err(OutOfRange {
            what: what.to_string(),
            distance_m: d,
            max_m,
        })
    }
}

impl Geo {
    /// Checks that the point is a finite, valid geodetic coordinate; `what`
    /// names it in the error (for example `terminal`).
    pub fn validate(&self, what: &str) -> Result<(), GeoError> {
        if !(self.lat_deg.is_finite() && (-90.0..=90.0).contains(&self.lat_deg)) {
            return Err(GeoError::BadLatitude {
                what: what.into(),
                value: self.lat_deg,
            });
        }
        if !(self.lon_deg.is_finite() && (-180.0..=360.0).contains(&self.lon_deg)) {
            return Err(GeoError::BadLongitude {
                what: what.into(),
                value: self.lon_deg,
            });
        }
        if !self.alt_m.is_finite() {
            return Err(GeoError::BadAltitude {
                what: what.into(),
                value: self.alt_m,
            });
        }
        Ok(())
    }

    /// Earth-centred, earth-fixed coordinates (m).
    pub fn to_ecef(&self) -> [f64; 3] {
        let (slat, clat) = self.lat_deg.to_radians().sin_cos();
        let (slon, clon) = self.lon_deg.to_radians().sin_cos();
        let n = WGS84_A_M / (1.0 - E2 * slat * slat).sqrt();
        [
            (n + self.alt_m) * clat * clon,
            (n + self.alt_m) * clat * slon,
            (n * (1.0 - E2) + self.alt_m) * slat,
        ]
    }

    /// The geodetic point of ECEF coordinates (iterative; converges to
    /// sub-millimetre in a few iterations anywhere off the poles' axis).
    pub fn from_ecef([x, y, z]: [f64; 3]) -> Geo {
        let p = x.hypot(y);
        let lon = y.atan2(x);
        let mut lat = z.atan2(p * (1.0 - E2));
        let mut alt = 0.0;
        for _ in 0..10 {
            let s = lat.sin();
            let n = WGS84_A_M / (1.0 - E2 * s * s).sqrt();
            let new_lat = if p > 1e-9 {
                alt = p / lat.cos() - n;
                z.atan2(p * (1.0 - E2 * n / (n + alt)))
            } else {
                alt = z.abs() - n * (1.0 - E2);
                lat
            };
            let done = (new_lat - lat).abs() < 1e-14;
            lat = new_lat;
            if done {
                break;
            }
        }
        Geo {
            lat_deg: lat.to_degrees(),
            lon_deg: lon.to_degrees(),
            alt_m: alt,
        }
    }
}

/// The local ENU frame with its origin at a geodetic point (the terminal).
#[derive(Debug, Clone, Copy)]
pub struct LocalFrame {
    origin: Geo,
    origin_ecef: [f64; 3],
    slat: f64,
    clat: f64,
    slon: f64,
    clon: f64,
}

impl LocalFrame {
    pub fn new(origin: Geo) -> Result<Self, GeoError> {
        origin.validate("terminal")?;
        let (slat, clat) = origin.lat_deg.to_radians().sin_cos();
        let (slon, clon) = origin.lon_deg.to_radians().sin_cos();
        Ok(LocalFrame {
            origin,
            origin_ecef: origin.to_ecef(),
            slat,
            clat,
            slon,
            clon,
        })
    }

    pub fn origin(&self) -> Geo {
        self.origin
    }

    pub fn to_enu(&self, p: Geo) -> Enu {
        let e = p.to_ecef();
        let d = [
            e[0] - self.origin_ecef[0],
            e[1] - self.origin_ecef[1],
            e[2] - self.origin_ecef[2],
        ];
        Enu {
            east_m: -self.slon * d[0] + self.clon * d[1],
            north_m: -self.slat * self.clon * d[0] - self.slat * self.slon * d[1]
                + self.clat * d[2],
            up_m: self.clat * self.clon * d[0] + self.clat * self.slon * d[1] + self.slat * d[2],
        }
    }

    pub fn to_geo(&self, p: Enu) -> Geo {
        let (e, n, u) = (p.east_m, p.north_m, p.up_m);
        let d = [
            -self.slon * e - self.slat * self.clon * n + self.clat * self.clon * u,
            self.clon * e - self.slat * self.slon * n + self.clat * self.slon * u,
            self.clat * n + self.slat * u,
        ];
        Geo::from_ecef([
            self.origin_ecef[0] + d[0],
            self.origin_ecef[1] + d[1],
            self.origin_ecef[2] + d[2],
        ])
    }

    /// The horizontal ENU position of a point at the given latitude and
    /// longitude flown at the terminal's altitude (the problem is planar:
    /// altitude is held, not planned).
    pub fn horizontal_enu_m(&self, lat_deg: f64, lon_deg: f64) -> [f64; 2] {
        let e = self.to_enu(Geo {
            lat_deg,
            lon_deg,
            alt_m: self.origin.alt_m,
        });
        [e.east_m, e.north_m]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64, tol: f64) -> bool {
        (a - b).abs() <= tol
    }

    #[test]
    fn ecef_known_values() {
        let e = Geo {
            lat_deg: 0.0,
            lon_deg: 0.0,
            alt_m: 0.0,
        }
        .to_ecef();
        assert!(close(e[0], 6_378_137.0, 1e-6) && close(e[1], 0.0, 1e-6) && close(e[2], 0.0, 1e-6));
        let p = Geo {
            lat_deg: 90.0,
            lon_deg: 0.0,
            alt_m: 0.0,
        }
        .to_ecef();
        // WGS84 semi-minor axis b = 6 356 752.314 245 m.
        assert!(close(p[2], 6_356_752.314_245, 1e-3), "{p:?}");
        assert!(close(p[0], 0.0, 1e-6));
        let e = Geo {
            lat_deg: 0.0,
            lon_deg: 90.0,
            alt_m: 100.0,
        }
        .to_ecef();
        assert!(close(e[1], 6_378_237.0, 1e-6) && close(e[0], 0.0, 1e-6));
    }

    #[test]
    fn meridian_and_parallel_distances_at_10_km() {
        // Terminal at 47.397742 N, 8.545594 E (the ArduPilot/PX4 SITL default).
        let o = Geo {
            lat_deg: 47.397742,
            lon_deg: 8.545594,
            alt_m: 0.0,
        };
        let f = LocalFrame::new(o).unwrap();
        let lat0 = o.lat_deg.to_radians();
        let m = |phi: f64| WGS84_A_M * (1.0 - E2) / (1.0 - E2 * phi.sin().powi(2)).powf(1.5);
        // 10 km north along the meridian: the arc length is the integral of
        // the meridian radius M(φ) (Simpson's rule, independent of the ECEF
        // path); the chord is shorter by arc³/(24 M²).
        let dphi = 10_000.0 / m(lat0);
        let k = 1000;
        let hstep = dphi / k as f64;
        let mut arc = m(lat0) + m(lat0 + dphi);
        for i in 1..k {
            arc += m(lat0 + i as f64 * hstep) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        arc *= hstep / 3.0;
        let p = f.to_enu(Geo {
            lat_deg: (lat0 + dphi).to_degrees(),
            ..o
        });
        assert!(close(p.east_m, 0.0, 1e-6), "{p:?}");
        let chord = (p.north_m.powi(2) + p.up_m.powi(2)).sqrt();
        let expect = arc - arc.powi(3) / (24.0 * m(lat0 + dphi / 2.0).powi(2));
        assert!(close(chord, expect, 0.01), "chord {chord} vs {expect}");
        // East: the parallel is a circle of radius N·cosφ about the polar axis,
        // so a point Δλ away lies exactly N·cosφ·sin(Δλ) east.
        let n = WGS84_A_M / (1.0 - E2 * lat0.sin().powi(2)).sqrt();
        let dlam: f64 = 10_000.0 / (n * lat0.cos());
        let p = f.horizontal_enu_m(o.lat_deg, o.lon_deg + dlam.to_degrees());
        let expect = n * lat0.cos() * dlam.sin();
        assert!(close(p[0], expect, 1e-6), "east {} vs {expect}", p[0]);
    }

    #[test]
    fn round_trip_is_sub_millimetre_over_10_km() {
        let o = Geo {
            lat_deg: -33.9,
            lon_deg: 151.2,
            alt_m: 30.0,
        };
        let f = LocalFrame::new(o).unwrap();
        for &(e, n, u) in &[
            (10_000.0, 0.0, 0.0),
            (-7_071.0, 7_071.0, 0.0),
            (3.0, -9_999.0, 50.0),
            (0.0, 0.0, 0.0),
        ] {
            let g = f.to_geo(Enu {
                east_m: e,
                north_m: n,
                up_m: u,
            });
            let back = f.to_enu(g);
            assert!(close(back.east_m, e, 1e-3), "{back:?}");
            assert!(close(back.north_m, n, 1e-3), "{back:?}");
            assert!(close(back.up_m, u, 1e-3), "{back:?}");
        }
        let g = f.to_geo(Enu {
            east_m: 0.0,
            north_m: 0.0,
            up_m: 0.0,
        });
        assert!(close(g.lat_deg, o.lat_deg, 1e-10) && close(g.lon_deg, o.lon_deg, 1e-10));
        assert!(close(g.alt_m, o.alt_m, 1e-4));
    }

    #[test]
    fn validation_names_the_point() {
        let bad = Geo {
            lat_deg: 91.0,
            lon_deg: 0.0,
            alt_m: 0.0,
        };
        let e = bad.validate("terminal").unwrap_err();
        assert!(e.to_string().starts_with("terminal latitude"), "{e}");
        let bad = Geo {
            lat_deg: 0.0,
            lon_deg: f64::NAN,
            alt_m: 0.0,
        };
        assert!(matches!(
            bad.validate("x"),
            Err(GeoError::BadLongitude { .. })
        ));
        assert!(
            LocalFrame::new(Geo {
                lat_deg: 0.0,
                lon_deg: 0.0,
                alt_m: f64::INFINITY
            })
            .is_err()
        );
    }
}
