//! The URL as a QR code in the terminal, for the tablet's camera (a lineman in gloves does
//! not type a 40-character token).

/// The URL as rows of Unicode half blocks, or `None` if it does not fit a QR code.
pub fn render(url: &str) -> Option<String> {
    let code = qrcode::QrCode::new(url.as_bytes()).ok()?;
    Some(
        code.render::<qrcode::render::unicode::Dense1x2>()
            .dark_color(qrcode::render::unicode::Dense1x2::Light)
            .light_color(qrcode::render::unicode::Dense1x2::Dark)
            .quiet_zone(true)
            .build(),
    )
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_url_becomes_a_square_code() {
        let s = super::render("http://192.168.4.1:8080/?token=abcdefghijkl").unwrap();
        let rows: Vec<&str> = s.lines().collect();
        assert!(rows.len() > 10);
        let w = rows[0].chars().count();
        assert!(rows.iter().all(|r| r.chars().count() == w));
    }
}
