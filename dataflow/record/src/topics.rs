//! `--topics` patterns: globs over a stream's topic (its key expression) or its
//! `<node>/<output>` name.

use globset::{GlobSet, GlobSetBuilder};

/// Which streams to record or replay. No pattern: all of them.
#[derive(Clone, Debug)]
pub struct TopicFilter {
    patterns: Vec<String>,
    set: GlobSet,
}

impl TopicFilter {
    /// Patterns such as `demos/*`, `*/tracks` or `psi/psi-laptop/**` (`*` stops at `/`).
    pub fn new(patterns: &[String]) -> Result<TopicFilter, crate::RecordError> {
        let bad = |pattern: &str, e: globset::Error| crate::RecordError::Topics {
            pattern: pattern.to_string(),
            reason: e.to_string(),
        };
        let mut b = GlobSetBuilder::new();
        for p in patterns {
            let glob = globset::GlobBuilder::new(p)
                .literal_separator(true)
                .build()
                .map_err(|e| bad(p, e))?;
            b.add(glob);
        }
        let set = b.build().map_err(|e| bad(&patterns.join(" "), e))?;
        Ok(TopicFilter {
            patterns: patterns.to_vec(),
            set,
        })
    }

    /// Everything.
    pub fn all() -> TopicFilter {
        TopicFilter {
            patterns: Vec::new(),
            set: GlobSet::empty(),
        }
    }

    pub fn is_all(&self) -> bool {
        self.patterns.is_empty()
    }

    /// Whether a stream with this topic (and `<node>/<output>` name, if known) is selected.
    pub fn matches(&self, topic: &str, stream: Option<&str>) -> bool {
        self.patterns.is_empty()
            || self.set.is_match(topic)
            || stream.is_some_and(|s| self.set.is_match(s))
    }

    pub fn patterns(&self) -> &[String] {
        &self.patterns
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_topic_or_stream_name() {
        let f = TopicFilter::new(&["demos/*".to_string()]).unwrap();
        assert!(f.matches("psi/g/demos/tracks", Some("demos/tracks")));
        assert!(!f.matches("psi/g/smooth/tracks", Some("smooth/tracks")));
        let f = TopicFilter::new(&["psi/g/**".to_string()]).unwrap();
        assert!(f.matches("psi/g/smooth/tracks", None));
        let f = TopicFilter::new(&["*/tracks".to_string()]).unwrap();
        assert!(f.matches("psi/g/smooth/tracks", Some("smooth/tracks")));
        assert!(
            !f.matches("psi/g/smooth/tracks", None),
            "`*` does not cross `/`"
        );
        assert!(TopicFilter::all().matches("anything", None));
        assert!(TopicFilter::new(&["[".to_string()]).is_err());
    }
}
