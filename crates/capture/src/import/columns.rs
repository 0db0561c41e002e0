//! A site's own sensor log -> gallop's `sensors.csv` rows: its column names and units
//! (`--columns t=time,range=dist:mm,pitch=tilt:rad,yaw=pan:deg`), its separator (comma,
//! semicolon or tab, a decimal comma beside the latter two) and its clock (seconds from the
//! recording's start, or absolute: RFC 3339 or Unix time).

use crate::meta::parse_utc;
use crate::sensors::{SensorRow, UNIX_TIME_MIN_S};
use crate::{num, quote, CaptureError};
use std::path::Path;
use time::OffsetDateTime;

/// Which of gallop's quantities a column holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Role {
    Time,
    Range,
    Pitch,
    Yaw,
}

impl Role {
    const ALL: [Role; 4] = [Role::Time, Role::Range, Role::Pitch, Role::Yaw];

    fn key(self) -> &'static str {
        match self {
            Role::Time => "t",
            Role::Range => "range",
            Role::Pitch => "pitch",
            Role::Yaw => "yaw",
        }
    }

    /// Units accepted, each with its factor to gallop's unit (s, m, deg).
    fn units(self) -> &'static [(&'static str, f64)] {
        match self {
            Role::Time => &[("s", 1.0), ("ms", 1e-3)],
            Role::Range => &[("m", 1.0), ("cm", 1e-2), ("mm", 1e-3)],
            Role::Pitch | Role::Yaw => &[("deg", 1.0), ("rad", 180.0 / std::f64::consts::PI)],
        }
    }

    /// gallop's own column, the default.
    fn own(self) -> Column {
        let (name, unit) = match self {
            Role::Time => ("t_s", "s"),
            Role::Range => ("range_m", "m"),
            Role::Pitch => ("pitch_deg", "deg"),
            Role::Yaw => ("yaw_deg", "deg"),
        };
        Column {
            name: name.into(),
            unit: unit.into(),
            factor: 1.0,
        }
    }
}

/// One column of the log: its name in the header, its unit and the factor to gallop's.
#[derive(Debug, Clone, PartialEq)]
pub struct Column {
    /// The header's name for it.
    pub name: String,
    /// Its unit as given (`mm`, `rad`, ...).
    pub unit: String,
    /// Multiplies a value into gallop's unit (seconds, metres, degrees).
    pub factor: f64,
}

/// Which column of a log is the time, the range, the pitch and the yaw, in what unit.
#[derive(Debug, Clone, PartialEq)]
pub struct ColumnMap {
    /// `[t, range, pitch, yaw]`.
    columns: [Column; 4],
}

impl Default for ColumnMap {
    /// gallop's own `t_s,range_m,pitch_deg,yaw_deg`.
    fn default() -> Self {
        ColumnMap {
            columns: Role::ALL.map(Role::own),
        }
    }
}

impl ColumnMap {
    /// Parses `t=time,range=dist:mm,pitch=tilt:rad,yaw=pan:deg`; a quantity left out keeps
    /// gallop's own column name and unit.
    pub fn parse(spec: &str) -> Result<Self, String> {
        let mut map = ColumnMap::default();
        let mut seen = Vec::new();
        for item in spec.split(',').map(str::trim).filter(|s| !s.is_empty()) {
            let Some((key, rest)) = item.split_once('=') else {
                return Err(format!(
                    "`{}` is not KEY=COLUMN[:UNIT] (e.g. range=dist:mm)",
                    quote(item)
                ));
            };
            let key = key.trim();
            let Some(role) = Role::ALL.into_iter().find(|r| r.key() == key) else {
                return Err(format!(
                    "`{}` is not one of the keys t, range, pitch, yaw",
                    quote(key)
                ));
            };
            if seen.contains(&role) {
                return Err(format!("`{key}` is given twice"));
            }
            seen.push(role);
            let own_unit = role.own().unit;
            let (name, unit) = match rest.rsplit_once(':') {
                Some((n, u)) => (n.trim(), u.trim()),
                None => (rest.trim(), own_unit.as_str()),
            };
            if name.is_empty() {
                return Err(format!("`{}` names no column", quote(item)));
            }
            let units = role.units();
            let Some(&(_, factor)) = units.iter().find(|(u, _)| *u == unit) else {
                let list: Vec<&str> = units.iter().map(|(u, _)| *u).collect();
                return Err(format!(
                    "unit `{}` of `{key}` is not one of {}",
                    quote(unit),
                    list.join(", ")
                ));
            };
            map.columns[role as usize] = Column {
                name: name.to_string(),
                unit: unit.to_string(),
                factor,
            };
        }
        Ok(map)
    }

    /// The columns, `[t, range, pitch, yaw]`.
    pub fn columns(&self) -> &[Column; 4] {
        &self.columns
    }
}

/// A log converted to gallop's rows, with what the conversion found.
#[derive(Debug, Clone, PartialEq)]
pub struct ConvertedLog {
    /// The rows, seconds from the video's first frame, metres and degrees.
    pub rows: Vec<SensorRow>,
    /// The log's times were absolute (aligned with the video's start time).
    pub absolute: bool,
    /// The log's line of each row (1-based), for messages about a row.
    pub lines: Vec<usize>,
}

/// The separator of a delimited text from its header: tab, semicolon, else comma.
fn separator(header: &str) -> u8 {
    if header.contains('\t') {
        b'\t'
    } else if header.contains(';') {
        b';'
    } else {
        b','
    }
}

/// One cell's time: seconds (relative), or an absolute time as Unix nanoseconds (integers:
/// an f64 of Unix seconds resolves only 0.2 us today, and RFC 3339 times are exact).
enum Stamp {
    Relative(f64),
    Absolute(i128),
}

/// Converts a sensor log's text into gallop's rows. `start` is the video's start (for
/// absolute times); `offset_s` is added to every time once relative to it.
pub fn convert_log(
    path: &Path,
    text: &str,
    map: &ColumnMap,
    start: Option<OffsetDateTime>,
    offset_s: f64,
) -> Result<ConvertedLog, CaptureError> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let bad = |line: Option<usize>, m: String| CaptureError::invalid(path, line, m);
    let header_line = text.lines().find(|l| !l.trim().is_empty()).unwrap_or("");
    if header_line.is_empty() {
        return Err(bad(
            None,
            "is empty; it needs a header and a row per reading".into(),
        ));
    }
    let sep = separator(header_line);
    let mut rdr = csv::ReaderBuilder::new()
        .delimiter(sep)
        .trim(csv::Trim::All)
        .from_reader(text.as_bytes());
    let header = rdr
        .headers()
        .map_err(|e| bad(Some(1), format!("cannot read the header: {e}")))?
        .clone();
    let shown = quote(&header.iter().collect::<Vec<_>>().join(","));
    let mut col = [0usize; 4];
    for (k, c) in map.columns.iter().enumerate() {
        col[k] = header.iter().position(|h| h == c.name).ok_or_else(|| {
            bad(
                Some(1),
                format!(
                    "no column `{}` for {} (header is `{shown}`); name the columns with --columns t=NAME,range=NAME:UNIT,pitch=NAME:UNIT,yaw=NAME:UNIT",
                    c.name,
                    Role::ALL[k].key()
                ),
            )
        })?;
    }
    let mut out = ConvertedLog {
        rows: Vec::new(),
        absolute: false,
        lines: Vec::new(),
    };
    let start_ns = start.map(|t| t.unix_timestamp_nanos());
    for rec in rdr.records() {
        let rec = rec.map_err(|e| bad(e.position().map(|p| p.line() as usize), e.to_string()))?;
        let line = rec.position().map(|p| p.line() as usize).unwrap_or(0);
        let raw = |k: usize| rec.get(col[k]).unwrap_or("");
        let number = |k: usize| -> Result<Option<f64>, CaptureError> {
            let cell = raw(k);
            if cell.is_empty() {
                return Ok(None);
            }
            // A semicolon- or tab-separated export from a European locale writes 1,5.
            let fixed = if sep != b',' {
                cell.replace(',', ".")
            } else {
                cell.to_string()
            };
            match fixed.parse::<f64>() {
                Ok(v) if v.is_finite() => Ok(Some(v * map.columns[k].factor)),
                _ => Err(bad(
                    Some(line),
                    format!(
                        "column `{}` holds `{}`, not a finite number ({})",
                        map.columns[k].name,
                        quote(cell),
                        map.columns[k].unit
                    ),
                )),
            }
        };
        let tcell = raw(0);
        let stamp = if tcell.is_empty() {
            return Err(bad(
                Some(line),
                format!("column `{}` (time) is empty", map.columns[0].name),
            ));
        } else if let Some(t) = number(0).ok().flatten() {
            if t.abs() >= UNIX_TIME_MIN_S {
                Stamp::Absolute((t * 1e9).round() as i128)
            } else {
                Stamp::Relative(t)
            }
        } else {
            let t = parse_utc(tcell).map_err(|e| {
                bad(
                    Some(line),
                    format!(
                        "column `{}` holds `{}`: neither seconds nor an absolute time: {e}",
                        map.columns[0].name,
                        quote(tcell)
                    ),
                )
            })?;
            Stamp::Absolute(t.unix_timestamp_nanos())
        };
        let absolute = matches!(stamp, Stamp::Absolute(_));
        if out.rows.is_empty() {
            out.absolute = absolute;
        } else if absolute != out.absolute {
            return Err(bad(
                Some(line),
                format!(
                    "column `{}` holds `{}`, {} time, but the first row's is {}: one log, one clock",
                    map.columns[0].name,
                    quote(tcell),
                    if absolute { "an absolute" } else { "a relative" },
                    if out.absolute { "absolute" } else { "relative" }
                ),
            ));
        }
        let t_s = match stamp {
            Stamp::Relative(t) => t + offset_s,
            Stamp::Absolute(t) => match start_ns {
                Some(s0) => (t - s0) as f64 * 1e-9 + offset_s,
                None => {
                    return Err(bad(
                        Some(line),
                        format!(
                            "the times are absolute (`{}`) but the video's start time is not known (its container has no creation_time): give it with --start-utc 2026-01-12T08:30:00Z",
                            quote(tcell)
                        ),
                    ))
                }
            },
        };
        let row = SensorRow {
            t_s,
            range_m: number(1)?,
            pitch_deg: number(2)?,
            yaw_deg: number(3)?,
        };
        check_row(&row, out.rows.last(), map).map_err(|m| bad(Some(line), m))?;
        out.rows.push(row);
        out.lines.push(line);
    }
    if out.rows.is_empty() {
        return Err(bad(None, "has a header but no readings".into()));
    }
    Ok(out)
}

/// The checks `sensors.csv` makes, in the log's own terms (its column names and units).
fn check_row(row: &SensorRow, before: Option<&SensorRow>, map: &ColumnMap) -> Result<(), String> {
    let c = &map.columns;
    if let Some(b) = before.filter(|b| row.t_s <= b.t_s) {
        return Err(format!(
            "column `{}`: the time {} s (from the video's start) is not after the previous row's {} s: rows must be sorted by time",
            c[0].name,
            num(row.t_s),
            num(b.t_s)
        ));
    }
    if let Some(r) = row.range_m.filter(|&r| r <= 0.0) {
        return Err(format!(
            "column `{}` = {} {} must be > 0",
            c[1].name,
            num(r / c[1].factor),
            c[1].unit
        ));
    }
    if let Some(p) = row.pitch_deg.filter(|p| p.abs() > 90.0) {
        return Err(format!(
            "column `{}` = {} {} is {} degrees, outside -90..90: is its unit right (--columns pitch={}:deg or :rad)?",
            c[2].name,
            num(p / c[2].factor),
            c[2].unit,
            num(p),
            c[2].name
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn convert(text: &str, spec: &str, start: Option<&str>) -> Result<ConvertedLog, String> {
        let map = ColumnMap::parse(spec).map_err(|e| e.to_string())?;
        let start = start.map(|s| parse_utc(s).unwrap());
        convert_log(Path::new("log.csv"), text, &map, start, 0.0).map_err(|e| e.to_string())
    }

    #[test]
    fn column_specs_parse_or_say_why() {
        let m = ColumnMap::parse("t=time,range=dist:mm,pitch=tilt:rad,yaw=pan:deg").unwrap();
        assert_eq!(m.columns()[1].name, "dist");
        assert_eq!(m.columns()[1].factor, 1e-3);
        let m = ColumnMap::parse("range=dist").unwrap();
        assert_eq!(m.columns()[0].name, "t_s");
        assert_eq!(m.columns()[1].unit, "m");
        for (spec, needle) in [
            (
                "range=dist:km",
                "unit `km` of `range` is not one of m, cm, mm",
            ),
            ("height=h", "`height` is not one of the keys"),
            ("range", "not KEY=COLUMN"),
            ("t=a,t=b", "`t` is given twice"),
            ("pitch=tilt:grad", "not one of deg, rad"),
        ] {
            let e = ColumnMap::parse(spec).unwrap_err();
            assert!(e.contains(needle), "{spec}: {e}");
        }
    }

    #[test]
    fn units_separators_and_decimal_commas() {
        let text = "time;dist;tilt;pan\n0;120500;0,5;10\n0,1;;0,6;10,5\n";
        let log = convert(
            text,
            "t=time,range=dist:mm,pitch=tilt:rad,yaw=pan:deg",
            None,
        )
        .unwrap();
        assert!(!log.absolute);
        assert_eq!(log.rows.len(), 2);
        assert!((log.rows[0].range_m.unwrap() - 120.5).abs() < 1e-12);
        assert!((log.rows[1].pitch_deg.unwrap() - 0.6f64.to_degrees()).abs() < 1e-12);
        assert_eq!(log.rows[1].range_m, None);
        assert_eq!(log.rows[1].yaw_deg, Some(10.5));
        let tab = "time\tdist\ttilt\tpan\n0\t12050\t30\t1\n";
        let log = convert(tab, "t=time,range=dist:cm,pitch=tilt,yaw=pan", None).unwrap();
        assert!((log.rows[0].range_m.unwrap() - 120.5).abs() < 1e-12);
    }

    #[test]
    fn absolute_times_align_with_the_video_start() {
        let text = "time,range_m,pitch_deg,yaw_deg\n2026-01-12T08:30:01.5Z,100,30,0\n2026-01-12T09:30:02+01:00,100,30,0\n";
        let log = convert(text, "t=time", Some("2026-01-12T08:30:00Z")).unwrap();
        assert!(log.absolute);
        assert!((log.rows[0].t_s - 1.5).abs() < 1e-6);
        assert!((log.rows[1].t_s - 2.0).abs() < 1e-6);
        let unix = "t_s,range_m,pitch_deg,yaw_deg\n1768206601.25,100,30,0\n";
        let log = convert(unix, "", Some("2026-01-12T08:30:00Z")).unwrap();
        assert!((log.rows[0].t_s - 1.25).abs() < 1e-5, "{}", log.rows[0].t_s);
        let ms = "ms,range_m,pitch_deg,yaw_deg\n1768206601250,100,30,0\n";
        let log = convert(ms, "t=ms:ms", Some("2026-01-12T08:30:00Z")).unwrap();
        assert!((log.rows[0].t_s - 1.25).abs() < 1e-5);
        let e = convert(unix, "", None).unwrap_err();
        assert!(e.contains("log.csv:2") && e.contains("--start-utc"), "{e}");
    }

    #[test]
    fn errors_name_the_file_line_column_and_value() {
        for (text, spec, needle) in [
            ("a,b\n0,1\n", "", "log.csv:1: no column `t_s` for t (header is `a,b`)"),
            (
                "time,dist,tilt,pan\n0,100,30,0\n0.1,x,30,0\n",
                "t=time,range=dist:mm,pitch=tilt,yaw=pan",
                "log.csv:3: column `dist` holds `x`, not a finite number (mm)",
            ),
            (
                "time,dist,tilt,pan\n0,100,3,0\n",
                "t=time,range=dist,pitch=tilt:rad,yaw=pan",
                "column `tilt` = 3 rad is 171.887",
            ),
            (
                "time,dist,tilt,pan\n0,-5,30,0\n",
                "t=time,range=dist:mm,pitch=tilt,yaw=pan",
                "column `dist` = -5 mm must be > 0",
            ),
            (
                "time,dist,tilt,pan\n1,5,30,0\n0.5,5,30,0\n",
                "t=time,range=dist,pitch=tilt,yaw=pan",
                "log.csv:3: column `time`: the time 0.5 s",
            ),
            (
                "time,dist,tilt,pan\nnoon,5,30,0\n",
                "t=time,range=dist,pitch=tilt,yaw=pan",
                "log.csv:2: column `time` holds `noon`: neither seconds nor an absolute time",
            ),
            (
                "time,dist,tilt,pan\n0,5,30,0\n2026-01-12T08:30:00Z,5,30,0\n",
                "t=time,range=dist,pitch=tilt,yaw=pan",
                "log.csv:3: column `time` holds `2026-01-12T08:30:00Z`, an absolute time, but the first row's is relative",
            ),
            ("time,dist\n", "t=time,range=dist", "no column `pitch_deg`"),
        ] {
            let e = convert(text, spec, Some("2026-01-12T08:30:00Z")).unwrap_err();
            assert!(e.contains(needle), "{text:?}: {e}");
        }
    }
}
