//! Wall-clock time in the two forms the outputs use: seconds since the Unix epoch (lock files, leases)
//! and a civil UTC time for people (`2026-12-16 07:40 UTC`: reports, lock holders).

use std::time::{SystemTime, UNIX_EPOCH};

/// Seconds since the Unix epoch, now.
pub fn unix_now() -> u64 {
    unix_seconds(SystemTime::now())
}

/// Seconds since the Unix epoch of `t` (0 before it).
pub fn unix_seconds(t: SystemTime) -> u64 {
    t.duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs())
}

/// A time as `2026-12-16 07:40 UTC` (days to a civil date by Howard Hinnant's algorithm).
pub fn utc_time(t: SystemTime) -> String {
    let secs = unix_seconds(t) as i64;
    let (days, rest) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!(
        "{year:04}-{month:02}-{day:02} {:02}:{:02} UTC",
        rest / 3600,
        rest % 3600 / 60
    )
}

/// [`utc_time`] of a number of seconds since the epoch.
pub fn utc_of_unix(secs: u64) -> String {
    utc_time(UNIX_EPOCH + std::time::Duration::from_secs(secs))
}
