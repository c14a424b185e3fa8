//! GNSS time scales. Everything inside DLE-PVT runs on GPS time ([`GpsTime`]); the other
//! scales convert at the edges:
//! - Galileo System Time: same rate and origin offset as GPST (no leap seconds); its native
//!   week counts from 1999-08-22 (GPS week 1024).
//! - BeiDou Time: GPST − 14 s, week 0 starts at GPS week 1356 (2006-01-01).
//! - GLONASS time: UTC(SU) + 3 h, so it carries the UTC leap seconds.
//! - UTC: GPST − leap seconds (18 s since 2017-01-01).

/// Seconds in a GPS week.
pub const SECONDS_PER_WEEK: f64 = 604_800.0;
/// BeiDou Time lags GPS time by this many seconds.
pub const BDT_OFFSET_S: f64 = 14.0;
/// GPS week in which BeiDou week 0 starts.
pub const BDT_WEEK_OFFSET: i32 = 1356;
/// GPS week in which Galileo week 0 starts.
pub const GST_WEEK_OFFSET: i32 = 1024;
/// GLONASS time is UTC(SU) + 3 h.
pub const GLONASS_UTC_OFFSET_S: f64 = 3.0 * 3600.0;

/// Days from 1970-01-01 to the GPS epoch 1980-01-06.
const GPS_EPOCH_UNIX_DAYS: i64 = 3657;
const SECONDS_PER_DAY: f64 = 86_400.0;

/// Errors of time conversions.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TimeError {
    /// A calendar field is out of its range (month 13, minute 61, ...).
    InvalidCalendar,
    /// The date lies before the GPS epoch 1980-01-06.
    BeforeGpsEpoch,
}

/// A GPS-time instant: week number since 1980-01-06 and seconds of week in `[0, 604800)`.
#[derive(Clone, Copy, Debug, PartialEq, PartialOrd)]
pub struct GpsTime {
    week: i32,
    tow: f64,
}

/// A broken-down calendar date and time of day in some time scale.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Calendar {
    /// Full year, e.g. 2020.
    pub year: i32,
    /// Month 1..=12.
    pub month: u8,
    /// Day of month 1..=31.
    pub day: u8,
    /// Hour 0..=23.
    pub hour: u8,
    /// Minute 0..=59.
    pub minute: u8,
    /// Seconds in `[0, 61)`.
    pub second: f64,
}

/// Leap seconds (GPST − UTC) and the UTC day (days since 1970-01-01) from which they apply.
const LEAP_SECONDS: [(i64, i32); 18] = [
    (4199, 1),   // 1981-07-01
    (4564, 2),   // 1982-07-01
    (4929, 3),   // 1983-07-01
    (5660, 4),   // 1985-07-01
    (6574, 5),   // 1988-01-01
    (7305, 6),   // 1990-01-01
    (7670, 7),   // 1991-01-01
    (8217, 8),   // 1992-07-01
    (8582, 9),   // 1993-07-01
    (8947, 10),  // 1994-07-01
    (9496, 11),  // 1996-01-01
    (10043, 12), // 1997-07-01
    (10592, 13), // 1999-01-01
    (13149, 14), // 2006-01-01
    (14245, 15), // 2009-01-01
    (15522, 16), // 2012-07-01
    (16617, 17), // 2015-07-01
    (17167, 18), // 2017-01-01
];

/// Days since 1970-01-01 of a proleptic Gregorian date (H. Hinnant's algorithm).
fn days_from_civil(year: i32, month: u8, day: u8) -> i64 {
    let y = i64::from(year) - i64::from(month <= 2);
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let m = i64::from(month);
    let mp = if m > 2 { m - 3 } else { m + 9 };
    let doy = (153 * mp + 2) / 5 + i64::from(day) - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// Inverse of [`days_from_civil`].
fn civil_from_days(days: i64) -> (i32, u8, u8) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    (year as i32, month as u8, day as u8)
}

impl Calendar {
    fn validate(&self) -> Result<(), TimeError> {
        let ok = (1..=12).contains(&self.month)
            && (1..=31).contains(&self.day)
            && self.hour <= 23
            && self.minute <= 59
            && self.second.is_finite()
            && (0.0..61.0).contains(&self.second)
            && (1900..=2200).contains(&self.year);
        if ok {
            Ok(())
        } else {
            Err(TimeError::InvalidCalendar)
        }
    }
}

impl GpsTime {
    /// The start of GPS time, 1980-01-06 00:00 (a placeholder for empty records).
    pub const ORIGIN: GpsTime = GpsTime { week: 0, tow: 0.0 };

    /// A time from a week and seconds of week; `tow` outside `[0, 604800)` (or negative
    /// weeks) are normalised into the right week.
    pub fn new(week: i32, tow: f64) -> GpsTime {
        GpsTime { week, tow: 0.0 }.add_seconds(tow)
    }

    /// GPS week number (continuous since 1980-01-06, no 1024 roll-over).
    pub fn week(self) -> i32 {
        self.week
    }

    /// Seconds of the GPS week.
    pub fn tow(self) -> f64 {
        self.tow
    }

    /// This time shifted by `seconds` (any sign, any size).
    pub fn add_seconds(self, seconds: f64) -> GpsTime {
        let mut tow = self.tow + seconds;
        let weeks = libm::floor(tow / SECONDS_PER_WEEK);
        tow -= weeks * SECONDS_PER_WEEK;
        // Guard the rounding edge where tow lands exactly on the week length.
        let mut week = self.week.saturating_add(weeks as i32);
        if tow >= SECONDS_PER_WEEK {
            tow -= SECONDS_PER_WEEK;
            week = week.saturating_add(1);
        }
        GpsTime { week, tow }
    }

    /// `self − other` in seconds.
    pub fn diff(self, other: GpsTime) -> f64 {
        (f64::from(self.week) - f64::from(other.week)) * SECONDS_PER_WEEK + (self.tow - other.tow)
    }

    /// `self` moved by whole weeks to within half a week of `reference` (resolves a time of
    /// week whose week is ambiguous).
    pub fn nearest_to(self, reference: GpsTime) -> GpsTime {
        let d = self.diff(reference);
        let weeks = libm::round(d / SECONDS_PER_WEEK);
        self.add_seconds(-weeks * SECONDS_PER_WEEK)
    }

    /// A GPS-time instant from a calendar date written in GPS time (RINEX observation epochs).
    pub fn from_calendar(cal: Calendar) -> Result<GpsTime, TimeError> {
        cal.validate()?;
        let days = days_from_civil(cal.year, cal.month, cal.day) - GPS_EPOCH_UNIX_DAYS;
        if days < 0 {
            return Err(TimeError::BeforeGpsEpoch);
        }
        let week = (days / 7) as i32;
        let tow = (days % 7) as f64 * SECONDS_PER_DAY + f64::from(cal.hour) * 3600.0 + f64::from(cal.minute) * 60.0 + cal.second;
        Ok(GpsTime::new(week, tow))
    }

    /// The calendar date of this instant in GPS time.
    pub fn to_calendar(self) -> Calendar {
        let day_of_week = libm::floor(self.tow / SECONDS_PER_DAY);
        let days = i64::from(self.week) * 7 + day_of_week as i64 + GPS_EPOCH_UNIX_DAYS;
        let (year, month, day) = civil_from_days(days);
        let sod = self.tow - day_of_week * SECONDS_PER_DAY;
        let hour = libm::floor(sod / 3600.0);
        let minute = libm::floor((sod - hour * 3600.0) / 60.0);
        Calendar { year, month, day, hour: hour as u8, minute: minute as u8, second: sod - hour * 3600.0 - minute * 60.0 }
    }

    /// A GPS-time instant from a UTC calendar date (leap seconds applied).
    pub fn from_utc(cal: Calendar) -> Result<GpsTime, TimeError> {
        cal.validate()?;
        let utc_day = days_from_civil(cal.year, cal.month, cal.day);
        let as_if_gps = GpsTime::from_calendar(cal)?;
        Ok(as_if_gps.add_seconds(f64::from(leap_seconds_at_utc_day(utc_day))))
    }

    /// A GPS-time instant from a GLONASS-time (UTC(SU) + 3 h) calendar date.
    pub fn from_glonass(cal: Calendar) -> Result<GpsTime, TimeError> {
        cal.validate()?;
        let as_if_gps = GpsTime::from_calendar(cal)?.add_seconds(-GLONASS_UTC_OFFSET_S);
        let utc_day = i64::from(as_if_gps.week) * 7 + libm::floor(as_if_gps.tow / SECONDS_PER_DAY) as i64 + GPS_EPOCH_UNIX_DAYS;
        Ok(as_if_gps.add_seconds(f64::from(leap_seconds_at_utc_day(utc_day))))
    }

    /// A GPS-time instant from a BeiDou week and seconds of week (BDT).
    pub fn from_bdt(bdt_week: i32, bdt_sow: f64) -> GpsTime {
        GpsTime::new(bdt_week.saturating_add(BDT_WEEK_OFFSET), bdt_sow + BDT_OFFSET_S)
    }

    /// This instant as BeiDou week and seconds of week.
    pub fn to_bdt(self) -> (i32, f64) {
        let t = self.add_seconds(-BDT_OFFSET_S);
        (t.week.saturating_sub(BDT_WEEK_OFFSET), t.tow)
    }

    /// A GPS-time instant from a native Galileo week (since 1999-08-22) and seconds of week.
    pub fn from_gst(gst_week: i32, tow: f64) -> GpsTime {
        GpsTime::new(gst_week.saturating_add(GST_WEEK_OFFSET), tow)
    }

    /// GPST − UTC (leap seconds) in force at this instant.
    pub fn leap_seconds(self) -> i32 {
        // Leap seconds change at UTC midnight; a few seconds of ambiguity on that day only.
        let day = i64::from(self.week) * 7 + libm::floor(self.tow / SECONDS_PER_DAY) as i64 + GPS_EPOCH_UNIX_DAYS;
        leap_seconds_at_utc_day(day)
    }
}

/// GPST − UTC on a UTC day given as days since 1970-01-01.
fn leap_seconds_at_utc_day(day: i64) -> i32 {
    LEAP_SECONDS.iter().rev().find(|(from, _)| day >= *from).map_or(0, |(_, leap)| *leap)
}

/// The full week number congruent to `truncated_week` modulo `modulus` (1024 for the GPS
/// LNAV 10-bit week, 8192 for CNAV, 4096 for Galileo) that lies nearest `reference_week`.
/// A modulus of 0 means the week is not truncated.
pub fn resolve_week_rollover(truncated_week: u16, modulus: u16, reference_week: i32) -> i32 {
    if modulus == 0 {
        return i32::from(truncated_week);
    }
    let (m, reference) = (i64::from(modulus), i64::from(reference_week));
    let base = reference - reference.rem_euclid(m) + i64::from(truncated_week) % m;
    let nearest = [base - m, base, base + m].into_iter().min_by_key(|w| (w - reference).abs()).unwrap_or(base);
    // Within one modulus of an i32 reference: saturates only at the end of the i32 weeks.
    i32::try_from(nearest).unwrap_or(if nearest > 0 { i32::MAX } else { i32::MIN })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cal(year: i32, month: u8, day: u8, hour: u8, minute: u8, second: f64) -> Calendar {
        Calendar { year, month, day, hour, minute, second }
    }

    #[test]
    fn calendar_to_gps_week_matches_published_values() {
        // RINEX header of the UCR rover: 2020-07-12 01:36:23.994 GPST = week 2114, TOW 5783.994.
        let t = GpsTime::from_calendar(cal(2020, 7, 12, 1, 36, 23.994)).unwrap();
        assert_eq!(t.week(), 2114);
        assert!((t.tow() - 5783.994).abs() < 1e-9);
        // smartLoc: 2016-06-06 11:10:41.7 GPST = week 1900, TOW 126641.7.
        let t = GpsTime::from_calendar(cal(2016, 6, 6, 11, 10, 41.7)).unwrap();
        assert_eq!((t.week(), (t.tow() * 10.0).round()), (1900, 1_266_417.0));
        // The first GPS week roll-over: 1999-08-22 00:00 = week 1024.
        let t = GpsTime::from_calendar(cal(1999, 8, 22, 0, 0, 0.0)).unwrap();
        assert_eq!((t.week(), t.tow()), (1024, 0.0));
        // Second roll-over: 2019-04-07 = week 2048.
        let t = GpsTime::from_calendar(cal(2019, 4, 7, 0, 0, 0.0)).unwrap();
        assert_eq!(t.week(), 2048);
    }

    #[test]
    fn calendar_round_trip() {
        let c = cal(2024, 6, 24, 8, 20, 0.5);
        let t = GpsTime::from_calendar(c).unwrap();
        assert_eq!((t.week(), t.tow()), (2320, 116_400.5));
        assert_eq!(t.to_calendar(), c);
        let c = cal(2000, 2, 29, 23, 59, 59.25);
        assert_eq!(GpsTime::from_calendar(c).unwrap().to_calendar(), c);
    }

    #[test]
    fn utc_and_glonass_carry_leap_seconds() {
        let utc = GpsTime::from_utc(cal(2020, 6, 3, 3, 0, 0.0)).unwrap();
        let gps = GpsTime::from_calendar(cal(2020, 6, 3, 3, 0, 18.0)).unwrap();
        assert_eq!(utc, gps);
        // 2016: 17 leap seconds; GLONASS time = UTC + 3 h.
        let glo = GpsTime::from_glonass(cal(2016, 6, 6, 3, 15, 0.0)).unwrap();
        let gps = GpsTime::from_calendar(cal(2016, 6, 6, 0, 15, 17.0)).unwrap();
        assert_eq!(glo, gps);
        assert_eq!(gps.leap_seconds(), 17);
        // Crossing midnight backwards: GLONASS 01:00 on June 7 is UTC 22:00 on June 6.
        let glo = GpsTime::from_glonass(cal(2016, 6, 7, 1, 0, 0.0)).unwrap();
        let gps = GpsTime::from_calendar(cal(2016, 6, 6, 22, 0, 17.0)).unwrap();
        assert_eq!(glo, gps);
        assert_eq!(GpsTime::from_calendar(cal(1981, 1, 1, 0, 0, 0.0)).unwrap().leap_seconds(), 0);
    }

    #[test]
    fn beidou_and_galileo_scales() {
        // BDT epoch 2006-01-01 00:00:00 UTC = GPST 2006-01-01 00:00:14 = week 1356, TOW 14.
        let t = GpsTime::from_bdt(0, 0.0);
        assert_eq!(t, GpsTime::from_calendar(cal(2006, 1, 1, 0, 0, 14.0)).unwrap());
        assert_eq!((t.week(), t.tow()), (1356, 14.0));
        let (w, sow) = GpsTime::new(2114, 10.0).to_bdt();
        assert_eq!((w, sow), (757, 604_796.0));
        assert_eq!(GpsTime::from_gst(1090, 5.0), GpsTime::new(2114, 5.0));
    }

    #[test]
    fn week_arithmetic_normalises() {
        let t = GpsTime::new(2114, 604_799.5).add_seconds(1.0);
        assert_eq!((t.week(), t.tow()), (2115, 0.5));
        let t = GpsTime::new(2114, 0.25).add_seconds(-0.5);
        assert_eq!((t.week(), t.tow()), (2113, 604_799.75));
        assert_eq!(GpsTime::new(2115, 1.0).diff(GpsTime::new(2114, 604_799.0)), 2.0);
    }

    #[test]
    fn week_rollover_resolution() {
        assert_eq!(resolve_week_rollover(2114 % 1024, 1024, 2100), 2114);
        assert_eq!(resolve_week_rollover(1023, 1024, 2048), 2047);
        assert_eq!(resolve_week_rollover(1, 1024, 2047), 2049);
        assert_eq!(resolve_week_rollover(5, 0, 10), 5);
    }

    #[test]
    fn invalid_calendars_are_errors() {
        assert_eq!(GpsTime::from_calendar(cal(2020, 13, 1, 0, 0, 0.0)), Err(TimeError::InvalidCalendar));
        assert_eq!(GpsTime::from_calendar(cal(2020, 1, 1, 0, 60, 0.0)), Err(TimeError::InvalidCalendar));
        assert_eq!(GpsTime::from_calendar(cal(2020, 1, 1, 0, 0, f64::NAN)), Err(TimeError::InvalidCalendar));
        assert_eq!(GpsTime::from_calendar(cal(1979, 1, 1, 0, 0, 0.0)), Err(TimeError::BeforeGpsEpoch));
    }
}
