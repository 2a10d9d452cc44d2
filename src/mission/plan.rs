//! QGroundControl `.plan` files (JSON, plan version 1, mission version 2):
//! `SimpleItem`s only; complex items (surveys, corridor scans) are refused
//! with a clear error because they need QGroundControl to expand them.
//!
//! Depends on serde_json and the parent's model.

use serde_json::{Value, json};

use super::{GeoPoint, Mission, MissionFileError, MissionItem};

fn fmt_err(what: &str, detail: impl Into<String>) -> MissionFileError {
    MissionFileError::Format {
        what: what.into(),
        detail: detail.into(),
    }
}

fn num(v: &Value) -> Option<f64> {
    match v {
        Value::Null => Some(f64::NAN),
        Value::Number(n) => n.as_f64(),
        _ => None,
    }
}

/// Parses a `.plan` document.
pub fn parse(text: &str) -> Result<Mission, MissionFileError> {
    let doc: Value =
        serde_json::from_str(text).map_err(|e| fmt_err(".plan", format!("invalid JSON: {e}")))?;
    if doc.get("fileType").and_then(Value::as_str) != Some("Plan") {
        return Err(fmt_err(".plan", "fileType is not \"Plan\""));
    }
    let mission = doc
        .get("mission")
        .ok_or_else(|| fmt_err(".plan", "no \"mission\" object"))?;
    let home = match mission.get("plannedHomePosition") {
        None | Some(Value::Null) => None,
        Some(Value::Array(a)) if a.len() == 3 => {
            let v: Option<Vec<f64>> = a.iter().map(num).collect();
            let v = v.ok_or_else(|| fmt_err("plannedHomePosition", "must hold 3 numbers"))?;
            Some(GeoPoint {
                lat_deg: v[0],
                lon_deg: v[1],
                alt_m: v[2],
            })
        }
        Some(_) => return Err(fmt_err("plannedHomePosition", "must be [lat, lon, alt]")),
    };
    let items_json = mission
        .get("items")
        .and_then(Value::as_array)
        .ok_or_else(|| fmt_err("mission.items", "missing or not an array"))?;
    let mut items = Vec::with_capacity(items_json.len());
    for (index, it) in items_json.iter().enumerate() {
        let bad = |detail: String| MissionFileError::Item {
            number: index + 1,
            detail,
        };
        let kind = it.get("type").and_then(Value::as_str).unwrap_or("");
        if kind != "SimpleItem" {
            return Err(bad(format!(
                "type {kind:?} is not supported (only SimpleItem; expand complex items in QGroundControl first)"
            )));
        }
        let int = |key: &str, max: u64| -> Result<u64, MissionFileError> {
            it.get(key)
                .and_then(Value::as_u64)
                .filter(|v| *v <= max)
                .ok_or_else(|| bad(format!("{key} missing or not an integer in 0..={max}")))
        };
        let command = int("command", u64::from(u16::MAX))? as u16;
        let frame = int("frame", u64::from(u8::MAX))? as u8;
        let params = it
            .get("params")
            .and_then(Value::as_array)
            .filter(|a| a.len() == 7)
            .ok_or_else(|| bad("params must be an array of 7 numbers or nulls".into()))?;
        let p: Option<Vec<f64>> = params.iter().map(num).collect();
        let p = p.ok_or_else(|| bad("params must be numbers or nulls".into()))?;
        let autocontinue = it
            .get("autoContinue")
            .map(|v| {
                v.as_bool()
                    .ok_or_else(|| bad("autoContinue must be a boolean".into()))
            })
            .transpose()?
            .unwrap_or(true);
        items.push(MissionItem {
            command,
            frame,
            params: [p[0] as f32, p[1] as f32, p[2] as f32, p[3] as f32],
            x: p[4],
            y: p[5],
            z: p[6] as f32,
            autocontinue,
        });
    }
    let m = Mission { home, items };
    m.validate()?;
    Ok(m)
}

fn jnum(v: f64) -> Value {
    if v.is_finite() { json!(v) } else { Value::Null }
}

/// Writes a `.plan` document (pretty JSON) that QGroundControl opens.
pub fn write(m: &Mission) -> String {
    let items: Vec<Value> = m
        .items
        .iter()
        .enumerate()
        .map(|(i, it)| {
            let mut params: Vec<Value> = it.params.iter().map(|p| jnum(f64::from(*p))).collect();
            params.extend([jnum(it.x), jnum(it.y), jnum(f64::from(it.z))]);
            json!({
                "type": "SimpleItem",
                "autoContinue": it.autocontinue,
                "command": it.command,
                "doJumpId": i + 1,
                "frame": it.frame,
                "params": params,
                "Altitude": jnum(f64::from(it.z)),
                "AltitudeMode": 1,
                "AMSLAltAboveTerrain": Value::Null,
            })
        })
        .collect();
    let home = m
        .home
        .map(|h| json!([h.lat_deg, h.lon_deg, h.alt_m]))
        .unwrap_or(Value::Null);
    let doc = json!({
        "fileType": "Plan",
        "groundStation": "mavdock",
        "version": 1,
        "geoFence": {"circles": [], "polygons": [], "version": 2},
        "rallyPoints": {"points": [], "version": 2},
        "mission": {
            "version": 2,
            "firmwareType": 3,
            "vehicleType": 2,
            "cruiseSpeed": 15,
            "hoverSpeed": 5,
            "plannedHomePosition": home,
            "items": items,
        },
    });
    let mut s = serde_json::to_string_pretty(&doc).expect("a JSON value always serialises");
    s.push('\n');
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Shaped like a file saved by QGroundControl 4.x (trimmed).
    const QGC: &str = r#"{
    "fileType": "Plan",
    "geoFence": {"circles": [], "polygons": [], "version": 2},
    "groundStation": "QGroundControl",
    "mission": {
        "cruiseSpeed": 15, "firmwareType": 3, "hoverSpeed": 5,
        "items": [
            {"AMSLAltAboveTerrain": null, "Altitude": 20, "AltitudeMode": 1, "autoContinue": true,
             "command": 22, "doJumpId": 1, "frame": 3, "params": [0, 0, 0, null, 47.3977419, 8.5455938, 20],
             "type": "SimpleItem"},
            {"autoContinue": true, "command": 178, "doJumpId": 2, "frame": 2,
             "params": [1, 6, -1, 0, 0, 0, 0], "type": "SimpleItem"},
            {"AMSLAltAboveTerrain": null, "Altitude": 20, "AltitudeMode": 1, "autoContinue": true,
             "command": 16, "doJumpId": 3, "frame": 3, "params": [0, 0, 0, null, 47.3980, 8.5460, 20],
             "type": "SimpleItem"}
        ],
        "plannedHomePosition": [47.3977419, 8.5455938, 488.1],
        "vehicleType": 2, "version": 2
    },
    "rallyPoints": {"points": [], "version": 2},
    "version": 1
}"#;

    #[test]
    fn reads_a_qgc_plan() {
        let m = parse(QGC).unwrap();
        assert_eq!(m.items.len(), 3);
        assert_eq!(m.home.unwrap().alt_m, 488.1);
        assert_eq!(m.items[0].command, 22);
        assert!(m.items[0].params[3].is_nan());
        assert_eq!(m.items[1].params[1], 6.0);
        assert_eq!(m.items[2].wire_x(), 473_980_000);
    }

    #[test]
    fn write_then_parse_is_identity_at_wire_precision() {
        let m = parse(QGC).unwrap();
        let back = parse(&write(&m)).unwrap();
        assert_eq!(back.home, m.home);
        assert_eq!(back.items.len(), m.items.len());
        for (a, b) in m.items.iter().zip(&back.items) {
            assert!(a.same_on_vehicle(b), "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn refuses_complex_items_and_bad_params_with_the_item_number() {
        let survey = QGC.replacen(r#""type": "SimpleItem"},"#, r#""type": "ComplexItem"},"#, 1);
        let e = parse(&survey).unwrap_err().to_string();
        assert!(
            e.contains("mission item 1 (counted from 1, home not counted)")
                && e.contains("ComplexItem"),
            "{e}"
        );
        let short = QGC.replacen("[1, 6, -1, 0, 0, 0, 0]", "[1, 6]", 1);
        let e = parse(&short).unwrap_err().to_string();
        assert!(
            e.contains("mission item 2 (counted from 1, home not counted)")
                && e.contains("7 numbers"),
            "{e}"
        );
        assert!(parse("{").is_err());
        assert!(parse(r#"{"fileType": "Other"}"#).is_err());
    }
}
