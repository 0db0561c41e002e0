//! `--site-profile site.toml` for the commands that measure (`measure`, `monitor`): the profile's
//! conductors, alarms and calibration fill in what the command line did not give. A flag the
//! user gave wins, silently; a profile field that does not fit the taps is an error naming
//! the profile and the field.

use super::common::{Arrangement, JobArgs};
use anyhow::{bail, Context};
use clap::parser::ValueSource;
use clap::ArgMatches;
use gallop_capture::site::{SiteArrangement, SiteProfile};
use std::ffi::OsString;
use std::path::Path;

/// Reads the profile `--site-profile` names, if any.
pub fn load(path: Option<&Path>) -> anyhow::Result<Option<SiteProfile>> {
    path.map(|p| SiteProfile::read(p).map_err(anyhow::Error::from))
        .transpose()
}

/// The arguments of subcommand `name` as the user typed them, parsed again by `A`'s own
/// definition: `apply_site` needs to tell a flag the user gave from a default, which the
/// derived struct no longer says. gallop has no global options, so the subcommand is always
/// the first argument.
pub fn command_line<A: clap::Args>(name: &'static str) -> anyhow::Result<ArgMatches> {
    let argv: Vec<OsString> = std::env::args_os().collect();
    if argv.get(1).map(|a| a == name) != Some(true) {
        bail!("internal: `gallop {name}` expected as the first argument");
    }
    let cmd = A::augment_args(clap::Command::new(name).no_binary_name(true));
    Ok(cmd.try_get_matches_from(&argv[2..])?)
}

/// Whether the user gave argument `id` (a field name of the clap struct).
fn given(matches: &ArgMatches, id: &str) -> bool {
    matches.value_source(id) == Some(ValueSource::CommandLine)
}

/// Fills `job` from `profile` where `matches` (the command line, see [`command_line`]) did
/// not give the flag; checks the profile's per-tap fields against the taps.
pub fn apply_site(
    job: &mut JobArgs,
    profile: &SiteProfile,
    matches: &ArgMatches,
) -> anyhow::Result<()> {
    let c = &profile.conductors;
    let a = &profile.alarms;
    if !given(matches, "calibration") {
        if let Some(p) = profile.calibration_path() {
            job.calibration = Some(p);
        }
    }
    if !given(matches, "alarm_amplitude_m") && a.amplitude_m.is_some() {
        job.alarm_amplitude_m = a.amplitude_m;
    }
    if !given(matches, "alarm_spacing_m") && a.min_spacing_m.is_some() {
        job.alarm_spacing_m = a.min_spacing_m;
    }
    if let (false, Some(names)) = (given(matches, "names"), &c.names) {
        job.names = names.clone();
    }
    if let (false, Some(g)) = (given(matches, "ground_wire"), c.ground_wire) {
        job.ground_wire = Some(g);
    }
    let p = &mut job.pipeline;
    if let (false, Some(l)) = (given(matches, "laser_conductor"), c.laser_conductor) {
        p.laser_conductor = l;
    }
    // The planes: a layout given on the command line replaces the profile's whole layout
    // (its offsets would otherwise override the arrangement the user asked for).
    let layout_given = ["arrangement", "phase_spacing_m", "plane_offsets_m"]
        .iter()
        .any(|id| given(matches, id));
    if !layout_given {
        if let Some(arr) = c.arrangement {
            p.arrangement = match arr {
                SiteArrangement::Vertical => Arrangement::Vertical,
                SiteArrangement::Horizontal => Arrangement::Horizontal,
            };
        }
        if p.arrangement == Arrangement::Horizontal {
            p.phase_spacing_m = p.phase_spacing_m.or(c.phase_spacing_m);
        }
        if let Some(o) = &c.plane_offsets_m {
            p.plane_offsets_m = o.clone();
        }
    }
    // With --auto the conductors are known only once detected: `check_taps` then.
    if !job.auto {
        check_taps(job, profile)?;
    }
    Ok(())
}

/// Checks the profile's per-tap fields that `job` took from it (names, ground wire, laser
/// conductor, plane offsets) against the job's taps, naming the profile's field: after
/// [`apply_site`], or once `--auto` has made the taps.
pub fn check_taps(job: &JobArgs, profile: &SiteProfile) -> anyhow::Result<()> {
    let taps = job.clicks.len();
    let tapped = if job.auto {
        "found by --auto"
    } else {
        "tapped"
    };
    let misfit = |field: &str, msg: String| Err(anyhow::Error::from(profile.misfit(field, msg)));
    // A per-conductor list must have one entry per conductor, an index must name one.
    let count = |field: &str, what: &str, n: Option<usize>| match n {
        Some(n) if n != taps => misfit(
            field,
            format!("has {n} {what}(s) but {taps} conductor(s) were {tapped}"),
        ),
        _ => Ok(()),
    };
    let index = |field: &str, i: Option<usize>| match i {
        Some(i) if i >= taps => misfit(
            field,
            format!("is tap {i} but only {taps} conductor(s) were {tapped} (taps count from 0)"),
        ),
        _ => Ok(()),
    };
    // Only the fields the profile set (a command-line flag overrides the profile's).
    let c = &profile.conductors;
    count(
        "conductors.names",
        "name",
        c.names.as_ref().filter(|n| **n == job.names).map(Vec::len),
    )?;
    index(
        "conductors.ground_wire",
        c.ground_wire.filter(|g| Some(*g) == job.ground_wire),
    )?;
    index(
        "conductors.laser_conductor",
        c.laser_conductor
            .filter(|l| *l == job.pipeline.laser_conductor),
    )?;
    count(
        "conductors.plane_offsets_m",
        "offset",
        c.plane_offsets_m
            .as_ref()
            .filter(|o| **o == job.pipeline.plane_offsets_m)
            .map(Vec::len),
    )
}

/// `measure`'s span azimuth: capture.json's, else the profile's.
pub fn span_azimuth_deg(capture: Option<f64>, profile: Option<&SiteProfile>) -> Option<f64> {
    capture.or(profile.and_then(|p| p.span_azimuth_deg))
}

/// Reads `--site-profile` and applies it to `job` for subcommand `name` (whose clap struct is `A`).
pub fn apply_from_command_line<A: clap::Args>(
    name: &'static str,
    job: &mut JobArgs,
) -> anyhow::Result<()> {
    let Some(profile) = load(job.site_profile.as_deref())? else {
        return Ok(());
    };
    let matches =
        command_line::<A>(name).context("re-reading the command line for --site-profile")?;
    apply_site(job, &profile, &matches)
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Args as _;

    /// `measure`'s arguments parsed from `args`, with their matches.
    fn parse(args: &[&str]) -> (JobArgs, ArgMatches) {
        let cmd = JobArgs::augment_args(clap::Command::new("t").no_binary_name(true));
        let m = cmd.try_get_matches_from(args).unwrap();
        let job = <JobArgs as clap::FromArgMatches>::from_arg_matches(&m).unwrap();
        (job, m)
    }

    fn profile(text: &str) -> SiteProfile {
        let mut p = SiteProfile::parse(text).unwrap();
        p.path = "/sites/a/site.toml".into();
        p
    }

    const SITE: &str = "[conductors]\narrangement = \"horizontal\"\nphase_spacing_m = 9.5\nnames = [\"L1\", \"L2\"]\nlaser_conductor = 1\n[alarms]\namplitude_m = 1.5\nmin_spacing_m = 4\n[camera]\ncalibration = \"cam.yml\"\n";

    #[test]
    fn the_profile_fills_what_the_command_line_did_not_give() {
        let (mut job, m) = parse(&["--click", "1,2", "--click", "3,4"]);
        apply_site(&mut job, &profile(SITE), &m).unwrap();
        assert_eq!(job.names, ["L1", "L2"]);
        assert_eq!(job.pipeline.laser_conductor, 1);
        assert_eq!(job.pipeline.arrangement, Arrangement::Horizontal);
        assert_eq!(job.pipeline.phase_spacing_m, Some(9.5));
        assert_eq!(job.alarm_amplitude_m, Some(1.5));
        assert_eq!(job.alarm_spacing_m, Some(4.0));
        assert_eq!(
            job.calibration.as_deref(),
            Some(Path::new("/sites/a/cam.yml"))
        );
    }

    #[test]
    fn a_flag_given_wins_over_the_profile() {
        let (mut job, m) = parse(&[
            "--click",
            "1,2",
            "--click",
            "3,4",
            "--names",
            "X,Y",
            "--laser-conductor",
            "0",
            "--arrangement",
            "vertical",
            "--alarm-amplitude-m",
            "2",
        ]);
        apply_site(&mut job, &profile(SITE), &m).unwrap();
        assert_eq!(job.names, ["X", "Y"]);
        // Given as its default value, still given.
        assert_eq!(job.pipeline.laser_conductor, 0);
        assert_eq!(job.pipeline.arrangement, Arrangement::Vertical);
        assert_eq!(job.pipeline.phase_spacing_m, None);
        assert_eq!(job.alarm_amplitude_m, Some(2.0));
        assert_eq!(job.alarm_spacing_m, Some(4.0));
        // And the result is a valid run configuration.
        assert!(job.pipeline.run_config(2, None).is_ok());
    }

    #[test]
    fn a_profile_field_that_does_not_fit_names_the_profile_and_the_field() {
        let (mut job, m) = parse(&["--click", "1,2", "--click", "3,4", "--click", "5,6"]);
        let e = apply_site(&mut job, &profile(SITE), &m)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("/sites/a/site.toml: conductors.names: has 2 name(s) but 3 conductor(s) were tapped"),
            "{e}"
        );
        let (mut job, m) = parse(&["--click", "1,2"]);
        let p = profile("[conductors]\nplane_offsets_m = [0, 10]\n");
        let e = apply_site(&mut job, &p, &m).unwrap_err().to_string();
        assert!(
            e.contains("conductors.plane_offsets_m: has 2 offset(s)"),
            "{e}"
        );
        let p = profile("[conductors]\nground_wire = 1\n");
        let e = apply_site(&mut job, &p, &m).unwrap_err().to_string();
        assert!(e.contains("conductors.ground_wire: is tap 1"), "{e}");
    }
}
