//! Graph problems, located in their file, rendered like rustc/miette diagnostics.

use std::fmt;
use std::sync::Arc;

use miette::{LabeledSpan, MietteDiagnostic, NamedSource, Report};

use crate::yaml::Loc;

/// One problem in a graph file.
#[derive(Clone, Debug, PartialEq)]
pub struct Problem {
    pub loc: Option<Loc>,
    pub message: String,
    /// Short text under the caret.
    pub label: String,
    pub help: Option<String>,
}

impl Problem {
    pub fn at(loc: Loc, message: impl Into<String>, label: impl Into<String>) -> Problem {
        Problem {
            loc: Some(loc),
            message: message.into(),
            label: label.into(),
            help: None,
        }
    }

    pub fn help(mut self, help: impl Into<String>) -> Problem {
        self.help = Some(help.into());
        self
    }
}

/// Every problem found in one graph file.
#[derive(Clone, Debug)]
pub struct GraphErrors {
    pub file: String,
    pub source: Arc<str>,
    pub problems: Vec<Problem>,
    /// The `--set` overrides applied to the file (a problem located at line 0 is in one of
    /// them, see [`crate::overrides`]).
    pub overrides: Vec<String>,
}

impl GraphErrors {
    /// The override a problem's value came from, if it did not come from the file.
    fn override_of(&self, p: &Problem) -> Option<&str> {
        let i = override_index(p.loc?)?;
        Some(self.overrides.get(i).map(String::as_str).unwrap_or("?"))
    }
}

impl GraphErrors {
    /// One miette report per problem, each with the source snippet at its location.
    pub fn reports(&self) -> Vec<Report> {
        self.problems
            .iter()
            .map(|p| {
                if let Some(o) = self.override_of(p) {
                    let mut d = MietteDiagnostic::new(format!("--set {o}: {}", p.message));
                    if let Some(h) = &p.help {
                        d = d.with_help(h.clone());
                    }
                    return Report::new(d);
                }
                let mut d = MietteDiagnostic::new(p.message.clone());
                if let Some(loc) = p.loc {
                    let len = token_len(&self.source, loc.offset);
                    d = d.with_label(LabeledSpan::at(
                        loc.offset..loc.offset + len,
                        p.label.clone(),
                    ));
                }
                if let Some(h) = &p.help {
                    d = d.with_help(h.clone());
                }
                Report::new(d)
                    .with_source_code(NamedSource::new(self.file.clone(), self.source.to_string()))
            })
            .collect()
    }

    /// All reports rendered as text (what `psi check` prints).
    pub fn render(&self) -> String {
        let mut out = String::new();
        for r in self.reports() {
            out.push_str(&format!("{r:?}\n"));
        }
        out.push_str(&format!(
            "{}: {} problem{} found\n",
            self.file,
            self.problems.len(),
            if self.problems.len() == 1 { "" } else { "s" }
        ));
        out
    }
}

/// `file:line:column: message`, one line per problem.
impl fmt::Display for GraphErrors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for (i, p) in self.problems.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            if let Some(o) = self.override_of(p) {
                write!(f, "{}: --set {o}: {}", self.file, p.message)?;
                continue;
            }
            match p.loc {
                Some(l) => write!(f, "{}:{}:{}: {}", self.file, l.line, l.column, p.message)?,
                None => write!(f, "{}: {}", self.file, p.message)?,
            }
        }
        Ok(())
    }
}

impl std::error::Error for GraphErrors {}

/// Length of the token starting at `offset` (a key, a scalar), at least 1.
fn token_len(source: &str, offset: usize) -> usize {
    let Some(rest) = source.get(offset..) else {
        return 0;
    };
    let n = rest
        .char_indices()
        .find(|&(_, c)| c.is_whitespace() || matches!(c, ':' | ',' | ']' | '}' | '#'))
        .map(|(i, _)| i)
        .unwrap_or(rest.len());
    n.max(rest.chars().next().map(char::len_utf8).unwrap_or(0))
}

/// The location every value of override `index` carries: line 0 marks "not from the file";
/// the column holds the override's number (1-based).
pub(crate) fn override_loc(index: usize) -> Loc {
    Loc {
        line: 0,
        column: index as u32 + 1,
        offset: 0,
    }
}

/// Which override (0-based) a location comes from, if any.
pub(crate) fn override_index(loc: Loc) -> Option<usize> {
    (loc.line == 0 && loc.column > 0).then(|| loc.column as usize - 1)
}
