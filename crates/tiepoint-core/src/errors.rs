//! Errors as the sentences people read.

/// An error and its causes as one sentence, `A: B: C`, leaving out a cause whose words the
/// text already holds: many errors print their source themselves (`cannot read F: {source}`)
/// and also return it as their source, which a plain walk of the chain would say twice.
pub fn sentence(err: &(dyn std::error::Error + 'static)) -> String {
    let mut out = err.to_string();
    let mut cause = err.source();
    while let Some(c) = cause {
        let s = c.to_string();
        if !s.is_empty() && !out.contains(&s) {
            out.push_str(": ");
            out.push_str(&s);
        }
        cause = c.source();
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[derive(Debug, thiserror::Error)]
    #[error("cannot read {path}: {source}")]
    struct Read {
        path: String,
        source: std::io::Error,
    }

    #[derive(Debug, thiserror::Error)]
    #[error("opening the project failed")]
    struct Outer {
        #[source]
        inner: Read,
    }

    #[test]
    fn a_cause_already_said_is_not_said_again() {
        let read = Read {
            path: "a.csv".into(),
            source: std::io::Error::from(std::io::ErrorKind::NotFound),
        };
        let said = read.to_string();
        assert_eq!(sentence(&read), said);
        let outer = Outer { inner: read };
        assert_eq!(
            sentence(&outer),
            format!("opening the project failed: {said}")
        );
    }
}
