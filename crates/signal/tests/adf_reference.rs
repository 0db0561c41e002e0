//! The Rust ADF test against statsmodels' `adfuller` on the same series
//! (`tools/adf-reference/adf_reference.py` wrote the expected values).

use gallop_signal::adf::adfuller;
use serde::Deserialize;

#[derive(Deserialize)]
struct Case {
    name: String,
    x: Vec<f64>,
    statistic: f64,
    p_value: f64,
    used_lag: usize,
    nobs: usize,
    critical_values: [f64; 3],
}

#[derive(Deserialize)]
struct File {
    cases: Vec<Case>,
}

#[test]
fn adf_matches_statsmodels() {
    let text = include_str!("data/adf_reference.json");
    let file: File = serde_json::from_str(text).expect("reference file parses");
    assert!(file.cases.len() >= 8);
    for c in &file.cases {
        let r = adfuller(&c.x).unwrap_or_else(|e| panic!("{}: {e}", c.name));
        assert_eq!(r.used_lag, c.used_lag, "{}: lag", c.name);
        assert_eq!(r.nobs, c.nobs, "{}: nobs", c.name);
        let rel = (r.statistic - c.statistic).abs() / c.statistic.abs();
        assert!(
            rel < 1e-8,
            "{}: statistic {} vs {}",
            c.name,
            r.statistic,
            c.statistic
        );
        // p-values span 1e-27..1: compare relative to the value (absolute near 1).
        let dp = (r.p_value - c.p_value).abs();
        assert!(
            dp <= 1e-9 + 1e-7 * c.p_value,
            "{}: p {} vs {}",
            c.name,
            r.p_value,
            c.p_value
        );
        for k in 0..3 {
            assert!(
                (r.critical_values[k] - c.critical_values[k]).abs() < 1e-10,
                "{}: crit",
                c.name
            );
        }
    }
}
