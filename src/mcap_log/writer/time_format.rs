//! UTC times as text: the stamp in file names and ISO 8601 for readers,
//! both from `humantime`'s RFC 3339 formatting.

use std::time::{Duration, SystemTime, UNIX_EPOCH};

/// The last second `humantime` formats (9999-12-31T23:59:59Z), s since
/// the Unix epoch.
const LAST_SECOND: u64 = 253_402_300_799;

/// `YYYYMMDDTHHMMSSZ` for `t` in UTC (times before 1970 print as 1970,
/// after 9999 as its last second).
pub(super) fn utc_stamp(t: SystemTime) -> String {
    let secs = t
        .duration_since(UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
        .min(LAST_SECOND);
    // `1970-01-01T00:00:00Z` without its separators.
    humantime::format_rfc3339_seconds(UNIX_EPOCH + Duration::from_secs(secs))
        .to_string()
        .replace(['-', ':'], "")
}

/// ISO 8601 UTC time of `ns` nanoseconds since the Unix epoch, to the
/// millisecond (truncated): `2026-12-13T09:34:36.015Z`.
///
/// ```
/// assert_eq!(afmfit::mcap_log::utc_from_ns(1_797_154_476_015_000_000), "2026-12-13T09:34:36.015Z");
/// ```
pub fn utc_from_ns(ns: u64) -> String {
    // u64 nanoseconds end in 2554, inside humantime's range.
    humantime::format_rfc3339_millis(UNIX_EPOCH + Duration::from_nanos(ns)).to_string()
}
