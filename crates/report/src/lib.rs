//! Sinks: report.json, displacement.csv, plots and overlays
