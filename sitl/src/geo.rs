//! Geodetic <-> local ENU conversion around the fleet's reference point.
//!
//! A tangent-plane approximation with the WGS84 meridian and prime-vertical
//! radii at the reference latitude: exact at the origin, millimetre-level over
//! the few kilometres a fleet covers. Pure; depends on nothing.

/// WGS84 semi-major axis (m).
const WGS84_A_M: f64 = 6_378_137.0;
/// WGS84 first eccentricity squared.
const WGS84_E2: f64 = 6.694_379_990_14e-3;

/// A geodetic point: degrees, metres above mean sea level.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Geo {
    pub lat_deg: f64,
    pub lon_deg: f64,
    pub alt_m: f64,
}

impl Default for Geo {
    /// The default fleet reference: ArduPilot's SITL default home (CMAC, Canberra).
    fn default() -> Self {
        Geo {
            lat_deg: -35.363_262,
            lon_deg: 149.165_237,
            alt_m: 584.0,
        }
    }
}

/// Local East-North-Up frame with its origin at a geodetic reference point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LocalFrame {
    origin: Geo,
    m_per_rad_lat: f64,
    m_per_rad_lon: f64,
}

impl LocalFrame {
    pub fn new(origin: Geo) -> Self {
        let phi = origin.lat_deg.to_radians();
        let s2 = phi.sin().powi(2);
        let n = WGS84_A_M / (1.0 - WGS84_E2 * s2).sqrt();
        let m = WGS84_A_M * (1.0 - WGS84_E2) / (1.0 - WGS84_E2 * s2).powf(1.5);
        LocalFrame {
            origin,
            m_per_rad_lat: m + origin.alt_m,
            m_per_rad_lon: (n + origin.alt_m) * phi.cos(),
        }
    }

    pub fn origin(&self) -> Geo {
        self.origin
    }

    /// ENU metres `[east, north, up]` (up above the origin's altitude) to geodetic.
    pub fn to_geo(&self, enu_m: [f64; 3]) -> Geo {
        Geo {
            lat_deg: self.origin.lat_deg + (enu_m[1] / self.m_per_rad_lat).to_degrees(),
            lon_deg: self.origin.lon_deg + (enu_m[0] / self.m_per_rad_lon).to_degrees(),
            alt_m: self.origin.alt_m + enu_m[2],
        }
    }

    /// Geodetic to ENU metres `[east, north, up]`.
    pub fn to_enu(&self, geo: Geo) -> [f64; 3] {
        [
            (geo.lon_deg - self.origin.lon_deg).to_radians() * self.m_per_rad_lon,
            (geo.lat_deg - self.origin.lat_deg).to_radians() * self.m_per_rad_lat,
            geo.alt_m - self.origin.alt_m,
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn round_trip_is_exact_to_micrometres() {
        let f = LocalFrame::new(Geo::default());
        for enu in [
            [0.0, 0.0, 0.0],
            [1234.5, -987.25, 30.0],
            [-3000.0, 2500.0, -5.0],
        ] {
            let back = f.to_enu(f.to_geo(enu));
            for k in 0..3 {
                assert!((back[k] - enu[k]).abs() < 1e-6, "{enu:?} -> {back:?}");
            }
        }
    }

    #[test]
    fn one_degree_of_latitude_is_about_111_km() {
        let f = LocalFrame::new(Geo {
            lat_deg: 0.0,
            lon_deg: 0.0,
            alt_m: 0.0,
        });
        let g = f.to_geo([0.0, 110_574.0, 0.0]);
        assert!((g.lat_deg - 1.0).abs() < 1e-3, "{g:?}");
        let g = f.to_geo([111_319.5, 0.0, 0.0]);
        assert!((g.lon_deg - 1.0).abs() < 1e-3, "{g:?}");
    }
}
