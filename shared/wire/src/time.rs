//! The one clock and the one calendar: wall-clock nanoseconds since the UNIX epoch, and
//! UTC civil dates for what is written for people (model files, certificates, the
//! emulated controller's `CDate`).

use std::time::{SystemTime, UNIX_EPOCH};

/// Wall-clock time in nanoseconds since the UNIX epoch: the one clock every timestamp uses.
pub fn now_ns() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| u64::try_from(d.as_nanos()).unwrap_or(u64::MAX))
        .unwrap_or(0)
}

/// The date (year, month, day) of day `days` since 1970-01-01, proleptic Gregorian
/// (H. Hinnant's civil-from-days: eras of 400 years starting on 1 March).
pub fn civil_from_days(days: i64) -> (i64, u8, u8) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = (doy - (153 * mp + 2) / 5 + 1) as u8;
    let month = if mp < 10 { mp + 3 } else { mp - 9 } as u8;
    (yoe + era * 400 + i64::from(month <= 2), month, day)
}

/// Seconds since the UNIX epoch as UTC `YYYY-MM-DD`, `T` or `sep`, `HH:MM:SS`.
pub fn date_time(secs: u64, sep: char) -> String {
    let rem = secs % 86_400;
    let (year, month, day) = civil_from_days((secs / 86_400) as i64);
    format!(
        "{year:04}-{month:02}-{day:02}{sep}{:02}:{:02}:{:02}",
        rem / 3600,
        rem / 60 % 60,
        rem % 60
    )
}

/// Seconds since the UNIX epoch as RFC 3339 UTC.
pub fn rfc3339(secs: u64) -> String {
    date_time(secs, 'T') + "Z"
}

/// The current time as RFC 3339 UTC, to the second.
pub fn now_rfc3339() -> String {
    rfc3339(now_ns() / 1_000_000_000)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rfc3339_matches_known_dates() {
        assert_eq!(rfc3339(0), "1970-01-01T00:00:00Z");
        assert_eq!(rfc3339(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(rfc3339(1_798_761_599), "2026-12-31T23:59:59Z");
        assert_eq!(date_time(1_798_761_599, ' '), "2026-12-31 23:59:59");
        assert_eq!(civil_from_days(-1), (1969, 12, 31));
    }
}
