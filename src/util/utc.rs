//! UTC timestamps for logs, without a date library: ISO 8601 to the second, from
//! [`std::time::SystemTime`], by the civil-from-days algorithm (Howard Hinnant's,
//! <https://howardhinnant.github.io/date_algorithms.html>).

use std::time::{SystemTime, UNIX_EPOCH};

/// `at` as `YYYY-MM-DDThh:mm:ssZ`. Times before 1970 read as 1970-01-01T00:00:00Z.
pub fn stamp(at: SystemTime) -> String {
    let secs = at.duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let (days, rem) = (secs / 86_400, secs % 86_400);
    let (y, m, d) = civil_from_days(days as i64);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// `hh:mm:ss` of `at`, UTC: for a list that shows one session.
pub fn time_of_day(at: SystemTime) -> String {
    stamp(at)[11..19].to_owned()
}

/// Year, month (1–12) and day (1–31) of the day `z` days after 1970-01-01.
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn stamps_agree_with_the_calendar() {
        let at = |s: u64| UNIX_EPOCH + Duration::from_secs(s);
        assert_eq!(stamp(at(0)), "1970-01-01T00:00:00Z");
        assert_eq!(stamp(at(1_798_070_400)), "2026-12-24T00:00:00Z");
        // The leap day of a century year divisible by 400, its last second.
        assert_eq!(stamp(at(951_782_400 + 86_399)), "2000-02-29T23:59:59Z");
        assert_eq!(time_of_day(at(1_798_070_400 + 8 * 3600 + 61)), "08:01:01");
        assert_eq!(
            stamp(UNIX_EPOCH - Duration::from_secs(5)),
            "1970-01-01T00:00:00Z"
        );
    }
}
