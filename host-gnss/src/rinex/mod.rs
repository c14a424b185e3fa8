//! RINEX 2.11 / 3.x readers (observation and navigation), into `shared-model` types.

pub mod nav;
pub mod obs;
pub mod write;

use crate::error::Problem;
use shared_model::gnss::satellite::{Constellation, SatId};
use shared_model::gnss::time::{Calendar, GpsTime};

/// Time scale of calendar dates in a file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TimeScale {
    /// GPS time (also Galileo System Time: same scale).
    Gps,
    /// GLONASS time (UTC(SU) + 3 h).
    Glonass,
    /// UTC.
    Utc,
    /// BeiDou Time.
    BeiDou,
}

/// A whitespace-separated `y m d h m s` date (2-digit years: 80-99 → 19xx, else 20xx) in
/// `scale`, as GPS time.
pub(crate) fn epoch_calendar(text: &str, year_digits: usize, scale: TimeScale) -> Result<GpsTime, Problem> {
    let parts: Vec<&str> = text.split_whitespace().collect();
    let [y, mo, d, h, mi, s] = parts[..] else {
        return Err(format!("'{}' is not a 'y m d h m s' date", text.trim()));
    };
    let int = |v: &str| v.parse::<i32>().map_err(|_| format!("'{v}' in date '{}' is not a number", text.trim()));
    let mut year = int(y)?;
    if year_digits == 2 || year < 100 {
        year += if year >= 80 { 1900 } else { 2000 };
    }
    let small = |v: &str| -> Result<u8, Problem> { u8::try_from(int(v)?).map_err(|_| format!("'{v}' out of range in date '{}'", text.trim())) };
    let second = s.parse::<f64>().map_err(|_| format!("'{s}' is not a number of seconds"))?;
    let cal = Calendar { year, month: small(mo)?, day: small(d)?, hour: small(h)?, minute: small(mi)?, second };
    let t = match scale {
        TimeScale::Gps => GpsTime::from_calendar(cal),
        TimeScale::Glonass => GpsTime::from_glonass(cal),
        TimeScale::Utc => GpsTime::from_utc(cal),
        TimeScale::BeiDou => GpsTime::from_calendar(cal).map(|t| t.add_seconds(shared_model::gnss::time::BDT_OFFSET_S)),
    };
    t.map_err(|e| format!("invalid calendar date '{}' ({e:?})", text.trim()))
}

/// A satellite field such as `G07`, `G 7`, ` 7` (RINEX 2 GPS) or `R20`; `Ok(None)` for
/// systems DLE-PVT does not use (SBAS, QZSS, IRNSS).
pub(crate) fn sat_id(field: &str) -> Result<Option<SatId>, Problem> {
    let mut chars = field.chars();
    let letter = chars.next().ok_or("empty satellite field")?;
    let number: String = chars.collect();
    let prn: u8 = number.trim().parse().map_err(|_| format!("'{field}' is not a satellite"))?;
    match Constellation::from_letter(letter) {
        Some(c) => SatId::new(c, prn).map(Some).ok_or_else(|| format!("satellite number out of range in '{field}'")),
        None if matches!(letter, 'S' | 'J' | 'I') => Ok(None),
        None => Err(format!("unknown satellite system in '{field}'")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn satellite_fields() {
        let g7 = SatId::new(Constellation::Gps, 7);
        assert_eq!(sat_id("G 7"), Ok(g7));
        assert_eq!(sat_id(" 7"), Ok(g7));
        assert_eq!(sat_id("G07"), Ok(g7));
        assert_eq!(sat_id("S20"), Ok(None));
        assert!(sat_id("G99").is_err());
        assert!(sat_id("X01").is_err());
        assert!(sat_id("").is_err());
    }

    #[test]
    fn dates_in_every_scale() {
        let g = epoch_calendar("16  6  6 11 10 41.7000000", 2, TimeScale::Gps).unwrap();
        assert_eq!((g.week(), (g.tow() * 10.0).round()), (1900, 1_266_417.0));
        let b = epoch_calendar("2020 07 12 00 00 00", 4, TimeScale::BeiDou).unwrap();
        assert_eq!(b.diff(epoch_calendar("2020 07 12 00 00 14", 4, TimeScale::Gps).unwrap()), 0.0);
        let u = epoch_calendar("2020 07 12 00 00 00", 4, TimeScale::Utc).unwrap();
        assert_eq!(u.diff(epoch_calendar("2020 07 12 00 00 18", 4, TimeScale::Gps).unwrap()), 0.0);
        assert!(epoch_calendar("2020 07 12 00 00", 4, TimeScale::Gps).is_err());
        assert!(epoch_calendar("2020 07 12 00 0x 00", 4, TimeScale::Gps).is_err());
    }
}
