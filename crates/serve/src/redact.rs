//! URLs' user names and passwords kept off the tablet.
//!
//! A camera's stream URL (`rtsp://user:password@10.0.0.9/stream`) is given to `gallop serve
//! --live` on the box; the monitor names its source in notes and errors. Everything the
//! terminal shows passes through [`redact`].

/// `text` with the user information of every URL in it (`scheme://USER:PASS@host`) replaced
/// by `***`.
pub fn redact(text: &str) -> String {
    let mut out = String::with_capacity(text.len());
    let mut rest = text;
    while let Some(i) = rest.find("://") {
        let (head, tail) = rest.split_at(i + 3);
        out.push_str(head);
        // The authority ends at the first '/', whitespace or quote; user information is what
        // comes before an '@' inside it.
        let end = tail
            .find(|c: char| c == '/' || c.is_whitespace() || c == '"' || c == '\'')
            .unwrap_or(tail.len());
        match tail[..end].rfind('@') {
            Some(at) => {
                out.push_str("***");
                rest = &tail[at..];
            }
            None => rest = tail,
        }
    }
    out.push_str(rest);
    out
}

#[cfg(test)]
mod tests {
    use super::redact;

    #[test]
    fn credentials_are_masked_wherever_a_url_stands() {
        assert_eq!(
            redact("rtsp://op:s3cret@10.0.0.9:554/s1: no frame in 15 s"),
            "rtsp://***@10.0.0.9:554/s1: no frame in 15 s"
        );
        assert_eq!(
            redact("from \"http://a:b@h/x\" and rtsp://h2/y"),
            "from \"http://***@h/x\" and rtsp://h2/y"
        );
        assert_eq!(redact("sim:lianyungang"), "sim:lianyungang");
        assert_eq!(redact("mailto a@b, /dev/video0"), "mailto a@b, /dev/video0");
    }
}
