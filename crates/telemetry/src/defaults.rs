//! Defaults for the command line: the device name and where the queue lives.

use std::path::PathBuf;

/// The host name as an MQTT topic level (`+`, `#`, `/` and control characters become `-`),
/// or `gallop` when there is none.
pub fn default_device() -> String {
    let host = gethostname::gethostname()
        .to_string_lossy()
        .trim()
        .to_string();
    let level: String = host
        .chars()
        .map(|c| {
            if matches!(c, '+' | '#' | '/') || c.is_control() {
                '-'
            } else {
                c
            }
        })
        .collect();
    if level.is_empty() {
        "gallop".into()
    } else {
        level
    }
}

/// `gallop-queue-<site>-<device>` under the platform's state directory (the cache directory
/// where there is none, e.g. on macOS and Windows), else under the current directory.
pub fn default_queue_dir(site: &str, device: &str) -> PathBuf {
    let base = dirs::state_dir()
        .or_else(dirs::cache_dir)
        .unwrap_or_else(|| PathBuf::from("."));
    base.join(format!("gallop-queue-{site}-{device}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_usable_topic_levels_and_folders() {
        let d = default_device();
        assert!(!d.is_empty() && !d.contains(['+', '#', '/']), "{d}");
        let q = default_queue_dir("s", "d");
        assert!(q.ends_with("gallop-queue-s-d"), "{}", q.display());
    }
}
