//! A place as people type or paste it: `44.0505, -123.0714` (latitude first, as maps copy
//! it), hemisphere letters (`44.0505 N 123.0714 W`, `N44.0505 W123.0714`), degrees and
//! minutes (`44 03.03 N, 123 04.284 W`), or degrees, minutes and seconds with or without
//! symbols (`44°03'01.8"N 123°04'17.0"W`). Refused with a sentence: a
//! latitude beyond ±90°, minutes or seconds of 60 or more, two latitudes, anything else.

/// (latitude, longitude) in degrees from typed text; an error says what is wrong.
pub fn parse_lat_lon(text: &str) -> Result<(f64, f64), String> {
    let help =
        "type the latitude, then the longitude: 44.0505, -123.0714 or 44°03'01.8\"N 123°04'17.0\"W";
    let tokens = tokenise(text);
    if tokens.is_empty() {
        return Err(format!("Nothing to go to: {help}."));
    }
    // Split into two coordinates: at a hemisphere letter that ends the first, else at a
    // comma, else half of the numbers each.
    let (first, second) = split(&tokens).ok_or_else(|| format!("\"{}\": {help}.", text.trim()))?;
    let a = coordinate(first).map_err(|e| format!("\"{}\": {e}; {help}.", text.trim()))?;
    let b = coordinate(second).map_err(|e| format!("\"{}\": {e}; {help}.", text.trim()))?;
    let (lat, lon) = match (a.axis, b.axis) {
        (Some(Axis::Lon), Some(Axis::Lon)) | (Some(Axis::Lat), Some(Axis::Lat)) => {
            return Err(format!(
                "\"{}\" gives two {}: {help}.",
                text.trim(),
                if a.axis == Some(Axis::Lat) {
                    "latitudes"
                } else {
                    "longitudes"
                }
            ));
        }
        (Some(Axis::Lon), _) | (_, Some(Axis::Lat)) => (b.degrees, a.degrees),
        _ => (a.degrees, b.degrees),
    };
    if !(-90.0..=90.0).contains(&lat) {
        return Err(format!(
            "latitude {lat}° is beyond ±90° (latitude comes first): {help}."
        ));
    }
    if !(-180.0..=360.0).contains(&lon) {
        return Err(format!("longitude {lon}° is beyond ±180°: {help}."));
    }
    let lon = if lon > 180.0 { lon - 360.0 } else { lon };
    Ok((lat, lon))
}

#[derive(Clone, Debug, PartialEq)]
enum Token {
    Number(f64),
    /// N, S, E or W.
    Hemisphere(char),
    /// A comma or semicolon between the two coordinates.
    Comma,
}

fn tokenise(text: &str) -> Vec<Token> {
    let mut out = Vec::new();
    let mut number = String::new();
    // With a semicolon between the coordinates, a comma is a decimal comma (44,05; -123,07).
    let decimal_comma = text.contains(';');
    let chars: Vec<char> = text.chars().collect();
    let letter = |i: Option<usize>| {
        i.and_then(|i| chars.get(i))
            .is_some_and(|c| c.is_alphabetic())
    };
    let flush = |number: &mut String, out: &mut Vec<Token>| {
        if !number.is_empty() {
            // A lone sign or a dot is not a number: keep it as one that fails below.
            out.push(Token::Number(number.parse().unwrap_or(f64::NAN)));
            number.clear();
        }
    };
    for (i, &c) in chars.iter().enumerate() {
        match c {
            '0'..='9' | '.' => number.push(c),
            ',' if decimal_comma => number.push('.'),
            '-' | '+' | '−' => {
                flush(&mut number, &mut out);
                number.push(if c == '+' { '+' } else { '-' });
            }
            // A hemisphere is a letter on its own, not one inside a word ("Lon", "East").
            'N' | 'S' | 'E' | 'W' | 'n' | 's' | 'e' | 'w'
                if !letter(i.checked_sub(1)) && !letter(Some(i + 1)) =>
            {
                flush(&mut number, &mut out);
                out.push(Token::Hemisphere(c.to_ascii_uppercase()));
            }
            ',' | ';' => {
                flush(&mut number, &mut out);
                out.push(Token::Comma);
            }
            // Degree, minute, second marks and spaces only separate numbers.
            _ => flush(&mut number, &mut out),
        }
    }
    flush(&mut number, &mut out);
    out
}

fn split(tokens: &[Token]) -> Option<(&[Token], &[Token])> {
    // A comma between numbers.
    if let Some(i) = tokens.iter().position(|t| *t == Token::Comma) {
        let (a, b) = (&tokens[..i], &tokens[i + 1..]);
        return (!a.is_empty() && !b.is_empty()).then_some((a, b));
    }
    // A hemisphere letter after the first numbers ("44 3 1.8 N 123 4 17 W"), or before
    // both ("N 44.05 W 123.07").
    let numbers = |s: &[Token]| s.iter().filter(|t| matches!(t, Token::Number(_))).count();
    let letters: Vec<usize> = tokens
        .iter()
        .enumerate()
        .filter(|(_, t)| matches!(t, Token::Hemisphere(_)))
        .map(|(i, _)| i)
        .collect();
    match letters.as_slice() {
        [first, ..] if *first > 0 && *first + 1 < tokens.len() => {
            Some((&tokens[..=*first], &tokens[*first + 1..]))
        }
        [0, second, ..] => Some((&tokens[..*second], &tokens[*second..])),
        _ => {
            let n = numbers(tokens);
            (n >= 2 && n % 2 == 0 && letters.len() <= 1).then(|| tokens.split_at(n / 2))
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Axis {
    Lat,
    Lon,
}

struct Coordinate {
    degrees: f64,
    axis: Option<Axis>,
}

/// One coordinate: 1–3 numbers (degrees, minutes, seconds) and at most one hemisphere.
fn coordinate(tokens: &[Token]) -> Result<Coordinate, String> {
    let mut numbers = Vec::new();
    let mut hemisphere = None;
    for t in tokens {
        match t {
            Token::Number(v) => numbers.push(*v),
            Token::Hemisphere(h) if hemisphere.is_none() => hemisphere = Some(*h),
            Token::Hemisphere(_) => return Err("two hemisphere letters in one coordinate".into()),
            Token::Comma => return Err("too many commas".into()),
        }
    }
    if numbers.iter().any(|v| !v.is_finite()) {
        return Err("a number cannot be read".into());
    }
    let (d, m, s) = match numbers.as_slice() {
        [d] => (*d, 0.0, 0.0),
        [d, m] => (*d, *m, 0.0),
        [d, m, s] => (*d, *m, *s),
        [] => return Err("a coordinate has no number".into()),
        _ => return Err("a coordinate has more than degrees, minutes and seconds".into()),
    };
    if numbers.len() > 1 && (d.fract() != 0.0 || !(0.0..60.0).contains(&m)) {
        return Err(format!(
            "{m} minutes: minutes go from 0 to 59 after whole degrees"
        ));
    }
    if numbers.len() > 2 && (m.fract() != 0.0 || !(0.0..60.0).contains(&s)) {
        return Err(format!(
            "{s} seconds: seconds go from 0 to 59.99 after whole minutes"
        ));
    }
    let magnitude = d.abs() + m / 60.0 + s / 3600.0;
    let negative = d.is_sign_negative();
    let (sign, axis) = match hemisphere {
        Some('N') => (1.0, Some(Axis::Lat)),
        Some('S') => (-1.0, Some(Axis::Lat)),
        Some('E') => (1.0, Some(Axis::Lon)),
        Some('W') => (-1.0, Some(Axis::Lon)),
        _ => (1.0, None),
    };
    if negative && hemisphere.is_some() {
        return Err("a minus sign and a hemisphere letter together".into());
    }
    Ok(Coordinate {
        degrees: if negative {
            -magnitude
        } else {
            sign * magnitude
        },
        axis,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(text: &str, lat: f64, lon: f64) {
        let (a, b) = parse_lat_lon(text).unwrap_or_else(|e| panic!("{text}: {e}"));
        assert!(
            (a - lat).abs() < 1e-6 && (b - lon).abs() < 1e-6,
            "{text}: {a}, {b}"
        );
    }

    #[test]
    fn places_are_read_as_people_type_them() {
        close("44.0505, -123.0714", 44.0505, -123.0714);
        close("  44.0505 -123.0714 ", 44.0505, -123.0714);
        close("44.0505;-123.0714", 44.0505, -123.0714);
        close("44.0505 N, 123.0714 W", 44.0505, -123.0714);
        close("44.0505N 123.0714W", 44.0505, -123.0714);
        close("N44.0505 W123.0714", 44.0505, -123.0714);
        close("123.0714 W, 44.0505 N", 44.0505, -123.0714);
        close(
            "44°03'01.8\"N 123°04'17.0\"W",
            44.0505,
            -(123.0 + 4.0 / 60.0 + 17.0 / 3600.0),
        );
        close(
            "44° 3′ 1.8″ N, 123° 4′ 17″ W",
            44.0505,
            -(123.0 + 4.0 / 60.0 + 17.0 / 3600.0),
        );
        close("44 03.03 N 123 04.284 W", 44.0505, -123.0714);
        close("-33.8568, 151.2153", -33.8568, 151.2153);
        close(
            "33°51'24.5\"S 151°12'55.1\"E",
            -(33.0 + 51.0 / 60.0 + 24.5 / 3600.0),
            151.0 + 12.0 / 60.0 + 55.1 / 3600.0,
        );
        close("51.1, 359.0", 51.1, -1.0);
        close("−33.8568, 151.2153", -33.8568, 151.2153);
        close("Lat 44.0505 Lon -123.0714", 44.0505, -123.0714);
        close("44,0505; -123,0714", 44.0505, -123.0714);
    }

    #[test]
    fn nonsense_gets_a_sentence() {
        for (text, says) in [
            ("", "Nothing to go to"),
            ("44.05", "type the latitude"),
            ("123.07, 44.05", "beyond ±90°"),
            ("44 61 0 N, 123 0 0 W", "minutes"),
            ("44 1 75 N, 123 0 0 W", "seconds"),
            ("44 N, 45 S", "two latitudes"),
            ("10 E 20 W", "two longitudes"),
            ("44.05, -200", "beyond ±180°"),
            ("abc", "type the latitude"),
            ("-, -", "cannot be read"),
            ("1 2 3 4 5 6 7 8", "more than degrees"),
        ] {
            let e = parse_lat_lon(text).unwrap_err();
            assert!(e.contains(says), "{text:?}: {e}");
        }
    }
}
