//! The three pixel-to-metre mappings, selectable with `--mapping`.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// How image coordinates become metres in a conductor's span plane.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Mapping {
    /// Metres per pixel at the laser range (`range / f`), no perspective correction: the
    /// paper's "without IPM" column. Vertical image motion is taken as vertical motion, so a
    /// camera looking up at elevation θ under-reads it by about `1 - cos θ`.
    Pixel,
    /// The paper's §3.6 method: vanishing point -> pitch and yaw, inverse perspective
    /// homography, yaw compensation in the top view, then the equidistant linear transform
    /// (piecewise horizontal scale `s_x(u)` from the laser range and the span geometry),
    /// iterated with the IPM.
    IpmElt,
    /// Exact geometry (the default): every pixel is back-projected through the full camera
    /// pose onto the conductor's vertical span plane, which the laser range places.
    #[default]
    SpanPlane,
}

impl Mapping {
    /// All mappings, in the order the benchmark prints them.
    pub const ALL: [Mapping; 3] = [Mapping::Pixel, Mapping::IpmElt, Mapping::SpanPlane];

    /// The command-line / report name.
    pub fn name(self) -> &'static str {
        match self {
            Mapping::Pixel => "pixel",
            Mapping::IpmElt => "ipm-elt",
            Mapping::SpanPlane => "span-plane",
        }
    }
}

impl fmt::Display for Mapping {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Mapping {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Mapping::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| {
                format!("unknown mapping `{s}`; expected one of pixel, ipm-elt, span-plane")
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for m in Mapping::ALL {
            assert_eq!(m.name().parse::<Mapping>().unwrap(), m);
            let json = serde_json::to_string(&m).unwrap();
            assert_eq!(json, format!("\"{}\"", m.name()));
        }
        assert_eq!(Mapping::default(), Mapping::SpanPlane);
        let e = "ipm".parse::<Mapping>().unwrap_err();
        assert!(e.contains("ipm-elt"), "{e}");
    }
}
