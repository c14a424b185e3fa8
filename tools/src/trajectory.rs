//! Trajectories for map tools, every point with its time: GeoJSON (RFC 7946: a
//! FeatureCollection of LineStrings, coordinates longitude, latitude, ellipsoidal height in
//! WGS-84 degrees and metres, the points' UTC times in the `coordTimes` property as map tools'
//! GPX/KML converters write them) and KML 2.2 (one Placemark per track, a `gx:Track` of
//! `when`/`gx:coord` pairs that Google Earth and GDAL read as a timed track).

use host_gnss::output::utc_iso8601;
use shared_model::gnss::geometry::ecef_to_geodetic;
use shared_model::gnss::time::GpsTime;
use shared_model::Vec3;

/// One named track of timed ECEF positions (m).
pub struct Track {
    /// Name (method or "truth").
    pub name: String,
    /// GPS time and position of each point, in time order.
    pub points: Vec<(GpsTime, Vec3)>,
}

/// `(longitude°, latitude°, height m)` of every point.
fn coordinates(track: &Track) -> Vec<(f64, f64, f64)> {
    track
        .points
        .iter()
        .map(|(_, p)| {
            let g = ecef_to_geodetic(p);
            (g.lon.to_degrees(), g.lat.to_degrees(), g.height)
        })
        .collect()
}

fn times(track: &Track) -> Vec<String> {
    track.points.iter().map(|(t, _)| utc_iso8601(*t)).collect()
}

/// The tracks as a GeoJSON FeatureCollection (properties `name` and `coordTimes` per LineString).
pub fn geojson(tracks: &[Track]) -> String {
    let features: Vec<serde_json::Value> = tracks
        .iter()
        .map(|t| {
            let coords: Vec<[f64; 3]> = coordinates(t).into_iter().map(|(lon, lat, h)| [lon, lat, h]).collect();
            serde_json::json!({"type": "Feature", "properties": {"name": t.name, "coordTimes": times(t)}, "geometry": {"type": "LineString", "coordinates": coords}})
        })
        .collect();
    serde_json::json!({"type": "FeatureCollection", "features": features}).to_string()
}

/// Escapes the five XML special characters.
fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;").replace('\'', "&apos;")
}

/// The tracks as a KML document, `document` its name.
pub fn kml(document: &str, tracks: &[Track]) -> String {
    let mut out = format!(
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<kml xmlns=\"http://www.opengis.net/kml/2.2\" xmlns:gx=\"http://www.google.com/kml/ext/2.2\">\n<Document>\n<name>{}</name>\n",
        xml_escape(document)
    );
    for t in tracks {
        let when: String = times(t).iter().map(|w| format!("<when>{w}</when>\n")).collect();
        let coords: String = coordinates(t).into_iter().map(|(lon, lat, h)| format!("<gx:coord>{lon:.9} {lat:.9} {h:.3}</gx:coord>\n")).collect();
        out += &format!(
            "<Placemark>\n<name>{}</name>\n<gx:Track>\n<altitudeMode>absolute</altitudeMode>\n{when}{coords}</gx:Track>\n</Placemark>\n",
            xml_escape(&t.name)
        );
    }
    out + "</Document>\n</kml>\n"
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_model::gnss::geometry::{geodetic_to_ecef, Geodetic};

    fn track() -> Track {
        let at = |lat: f64, lon: f64| geodetic_to_ecef(&Geodetic { lat: lat.to_radians(), lon: lon.to_radians(), height: 40.0 });
        let t0 = GpsTime::new(2200, 3600.0);
        Track { name: "DLE <&> PVT".into(), points: vec![(t0, at(35.1, 136.9)), (t0.add_seconds(0.2), at(35.2, 137.0))] }
    }

    #[test]
    fn geojson_has_longitude_first_coordinates() {
        let v: serde_json::Value = serde_json::from_str(&geojson(&[track()])).unwrap();
        let f = &v["features"][0];
        assert_eq!(f["properties"]["name"], "DLE <&> PVT");
        assert_eq!(f["geometry"]["type"], "LineString");
        let c = f["geometry"]["coordinates"].as_array().unwrap();
        assert_eq!(c.len(), 2);
        assert!((c[1][0].as_f64().unwrap() - 137.0).abs() < 1e-9);
        assert!((c[1][1].as_f64().unwrap() - 35.2).abs() < 1e-9);
        assert!((c[1][2].as_f64().unwrap() - 40.0).abs() < 1e-6);
        // GPS week 2200 began 2022-03-06; 18 leap seconds.
        assert_eq!(f["properties"]["coordTimes"][1], "2022-03-06T00:59:42.200Z");
    }

    #[test]
    fn kml_lists_the_coordinates_and_escapes_names() {
        let k = kml("Nagoya", &[track()]);
        assert!(k.contains("<name>DLE &lt;&amp;&gt; PVT</name>"));
        assert!(k.contains("<when>2022-03-06T00:59:42.000Z</when>\n<when>2022-03-06T00:59:42.200Z</when>\n<gx:coord>136.900000000 35.100000000 40.000</gx:coord>\n<gx:coord>137.000000000 35.200000000 40.000</gx:coord>"), "{k}");
        assert!(k.trim_end().ends_with("</kml>"));
    }
}
