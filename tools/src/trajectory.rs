//! Trajectories for map tools, every point with its time: GeoJSON (RFC 7946: a
//! FeatureCollection of LineStrings, coordinates longitude, latitude, ellipsoidal height in
//! WGS-84 degrees and metres, the points' UTC times in the `coordTimes` property as map tools'
//! GPX/KML converters write them) and KML 2.2 (one Placemark per track, a `gx:Track` of
//! `when`/`gx:coord` pairs that Google Earth and GDAL read as a timed track).

use host_gnss::output::utc_iso8601;
use shared_model::gnss::geometry::ecef_to_geodetic;
use shared_model::gnss::time::GpsTime;
use shared_model::Vec3;
use std::fs::File;
use std::io::{self, BufReader, BufWriter, Read, Write};
use std::path::{Path, PathBuf};

/// One named track of timed ECEF positions (m).
pub struct Track {
    /// Name (method or "truth").
    pub name: String,
    /// GPS time and position of each point, in time order.
    pub points: Vec<(GpsTime, Vec3)>,
}

/// A named track whose timed ECEF positions (m) can be gone through in time order as often as
/// a writer needs (the formats list the times and the positions apart).
pub trait TrackPoints {
    /// Name (method or "truth").
    fn name(&self) -> &str;
    /// Calls `point` with each point in time order.
    fn visit(&self, point: &mut dyn FnMut(GpsTime, &Vec3) -> io::Result<()>) -> io::Result<()>;
}

impl TrackPoints for Track {
    fn name(&self) -> &str {
        &self.name
    }

    fn visit(&self, point: &mut dyn FnMut(GpsTime, &Vec3) -> io::Result<()>) -> io::Result<()> {
        self.points.iter().try_for_each(|(t, p)| point(*t, p))
    }
}

/// Bytes of one point in a [`SpilledTrack`]'s file: week (i32), seconds of week and ECEF x, y,
/// z (f64), little-endian.
const SPILLED_POINT: usize = 36;

/// A track whose points go to a file as they come instead of staying in memory, so that a
/// track of any length costs a fixed amount of memory; the file is removed when it is dropped.
pub struct SpilledTrack {
    name: String,
    path: PathBuf,
    writer: Option<BufWriter<File>>,
}

impl SpilledTrack {
    /// An empty track named `name` spilling to `path` (created or truncated).
    pub fn create(path: &Path, name: String) -> io::Result<Self> {
        let writer = BufWriter::new(File::create(path)?);
        Ok(SpilledTrack { name, path: path.to_path_buf(), writer: Some(writer) })
    }

    /// Appends a point (after every point before it in time).
    pub fn push(&mut self, t: GpsTime, pos: &Vec3) -> io::Result<()> {
        let writer = self.writer.as_mut().ok_or_else(|| io::Error::other("the track is finished"))?;
        let mut record = [0; SPILLED_POINT];
        record[..4].copy_from_slice(&t.week().to_le_bytes());
        for (k, v) in [t.tow(), pos.x, pos.y, pos.z].iter().enumerate() {
            record[4 + 8 * k..12 + 8 * k].copy_from_slice(&v.to_le_bytes());
        }
        writer.write_all(&record)
    }

    /// Writes the last points out; the track can then be visited.
    pub fn finish(&mut self) -> io::Result<()> {
        self.writer.take().map_or(Ok(()), |mut w| w.flush())
    }
}

impl TrackPoints for SpilledTrack {
    fn name(&self) -> &str {
        &self.name
    }

    fn visit(&self, point: &mut dyn FnMut(GpsTime, &Vec3) -> io::Result<()>) -> io::Result<()> {
        if self.writer.is_some() {
            return Err(io::Error::other("the track is not finished"));
        }
        let mut reader = BufReader::new(File::open(&self.path)?);
        let mut record = [0; SPILLED_POINT];
        loop {
            match reader.read_exact(&mut record) {
                Ok(()) => {}
                Err(e) if e.kind() == io::ErrorKind::UnexpectedEof => return Ok(()),
                Err(e) => return Err(e),
            }
            let f = |k: usize| f64::from_le_bytes(record[4 + 8 * k..12 + 8 * k].try_into().unwrap_or_default());
            let week = i32::from_le_bytes(record[..4].try_into().unwrap_or_default());
            point(GpsTime::new(week, f(0)), &Vec3::new(f(1), f(2), f(3)))?;
        }
    }
}

impl Drop for SpilledTrack {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.path);
    }
}

/// `(longitude°, latitude°, height m)` of a point.
fn lon_lat_height(p: &Vec3) -> (f64, f64, f64) {
    let g = ecef_to_geodetic(p);
    (g.lon.to_degrees(), g.lat.to_degrees(), g.height)
}

/// Writes `item` of each point of `track`, separated by commas.
fn comma_separated(out: &mut dyn Write, track: &dyn TrackPoints, item: &dyn Fn(GpsTime, &Vec3) -> String) -> io::Result<()> {
    let mut first = true;
    track.visit(&mut |t, p| {
        if !std::mem::take(&mut first) {
            out.write_all(b",")?;
        }
        out.write_all(item(t, p).as_bytes())
    })
}

/// Writes the tracks as a GeoJSON FeatureCollection (properties `name` and `coordTimes` per
/// LineString; members in the order serde_json writes them).
pub fn write_geojson(out: &mut dyn Write, tracks: &[&dyn TrackPoints]) -> io::Result<()> {
    out.write_all(b"{\"features\":[")?;
    for (k, track) in tracks.iter().enumerate() {
        if k > 0 {
            out.write_all(b",")?;
        }
        out.write_all(b"{\"geometry\":{\"coordinates\":[")?;
        comma_separated(out, *track, &|_, p| {
            let (lon, lat, h) = lon_lat_height(p);
            json(&[lon, lat, h])
        })?;
        out.write_all(b"],\"type\":\"LineString\"},\"properties\":{\"coordTimes\":[")?;
        comma_separated(out, *track, &|t, _| json(&utc_iso8601(t)))?;
        write!(out, "],\"name\":{}}},\"type\":\"Feature\"}}", json(&track.name().to_string()))?;
    }
    out.write_all(b"],\"type\":\"FeatureCollection\"}")
}

/// serde_json's text of a value, for the writers' pieces.
fn json(value: &impl serde::Serialize) -> String {
    serde_json::to_string(value).unwrap_or_else(|_| "null".into())
}

/// The tracks as a GeoJSON FeatureCollection ([`write_geojson`]).
pub fn geojson(tracks: &[Track]) -> String {
    let refs: Vec<&dyn TrackPoints> = tracks.iter().map(|t| t as &dyn TrackPoints).collect();
    let mut out = Vec::new();
    // Writing to memory cannot fail.
    let _ = write_geojson(&mut out, &refs);
    String::from_utf8(out).unwrap_or_default()
}

/// Escapes the five XML special characters.
fn xml_escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;").replace('\'', "&apos;")
}

/// Writes the tracks as a KML document, `document` its name.
pub fn write_kml(out: &mut dyn Write, document: &str, tracks: &[&dyn TrackPoints]) -> io::Result<()> {
    write!(
        out,
        "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<kml xmlns=\"http://www.opengis.net/kml/2.2\" xmlns:gx=\"http://www.google.com/kml/ext/2.2\">\n<Document>\n<name>{}</name>\n",
        xml_escape(document)
    )?;
    for t in tracks {
        write!(out, "<Placemark>\n<name>{}</name>\n<gx:Track>\n<altitudeMode>absolute</altitudeMode>\n", xml_escape(t.name()))?;
        t.visit(&mut |time, _| writeln!(out, "<when>{}</when>", utc_iso8601(time)))?;
        t.visit(&mut |_, p| {
            let (lon, lat, h) = lon_lat_height(p);
            writeln!(out, "<gx:coord>{lon:.9} {lat:.9} {h:.3}</gx:coord>")
        })?;
        out.write_all(b"</gx:Track>\n</Placemark>\n")?;
    }
    out.write_all(b"</Document>\n</kml>\n")
}

/// The tracks as a KML document ([`write_kml`]).
pub fn kml(document: &str, tracks: &[Track]) -> String {
    let refs: Vec<&dyn TrackPoints> = tracks.iter().map(|t| t as &dyn TrackPoints).collect();
    let mut out = Vec::new();
    // Writing to memory cannot fail.
    let _ = write_kml(&mut out, document, &refs);
    String::from_utf8(out).unwrap_or_default()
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
