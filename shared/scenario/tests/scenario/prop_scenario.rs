//! Property tests of the scenario parser and the site builder on mutated scenario text
//! (README, "Faults and bad input": a malformed, incomplete or contradictory scenario,
//! out-of-range numbers, oversize grids get a clear error, never a panic).
//!
//! What is checked, and why: `config/small.toml` is mutated 1 to 4 times (delete or
//! duplicate a line; replace a number by a random finite, NaN, infinite, negative, tiny or
//! huge value; replace a value by a string, array, table, bool or date; truncate at a
//! random byte; insert random bytes), then
//! - `Scenario::from_toml_str` never panics: it returns `Ok` or a `ScenarioError` whose
//!   message is not empty;
//! - whenever it returns `Ok`, `validate` passes again (parsing validated it) and, for grids
//!   of at most 40 000 cells (to bound the work), `Site::build` never panics either: it
//!   returns an error with a message, or a site whose prior is a valid Gaussian in every
//!   cell (finite mean > 0, finite var > 0, as docs/model.md requires of `m_i`), whose truth and
//!   texture are finite and > 0, whose passability is 0/1, and whose rover start and goal
//!   are passable when they lie well inside a `site.keep_clear_m` disk (the generator's
//!   promise; elsewhere the rover planner refuses a blocked start or goal).
//!
//! Most mutations are refused by the parser or by validation, which is cheap; the few that
//! build a site dominate the run time, hence the modest case count.

use std::path::Path;

use proptest::prelude::*;
use wtm_scenario::{Scenario, Site};

fn small_toml() -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/small.toml");
    std::fs::read_to_string(path).expect("config/small.toml")
}

/// Byte ranges of the number literals of `text` (digits with sign, fraction, exponent),
/// outside comments and strings.
fn number_spans(text: &str) -> Vec<(usize, usize)> {
    let b = text.as_bytes();
    let mut spans = Vec::new();
    let (mut i, mut in_comment, mut in_string) = (0, false, false);
    while i < b.len() {
        let c = b[i];
        if c == b'\n' {
            in_comment = false;
        } else if in_comment {
        } else if c == b'"' {
            in_string = !in_string;
        } else if !in_string && c == b'#' {
            in_comment = true;
        } else if !in_string
            && (c.is_ascii_digit()
                || ((c == b'-' || c == b'+') && b.get(i + 1).is_some_and(u8::is_ascii_digit)))
            && (i == 0 || !(b[i - 1].is_ascii_alphanumeric() || b[i - 1] == b'_' || b[i - 1] == b'.'))
        {
            let start = i;
            i += 1;
            while i < b.len()
                && (b[i].is_ascii_digit()
                    || matches!(b[i], b'.' | b'e' | b'E' | b'_')
                    || (matches!(b[i], b'-' | b'+') && matches!(b[i - 1], b'e' | b'E')))
            {
                i += 1;
            }
            spans.push((start, i));
            continue;
        }
        i += 1;
    }
    spans
}

/// A number to put in place of another: random finite values, and every edge case.
fn number_text() -> impl Strategy<Value = String> {
    prop_oneof![
        3 => prop::sample::select(vec![
            "nan", "+nan", "-nan", "inf", "+inf", "-inf", "0", "-0", "0.0", "-0.0", "-1", "-1.0",
            "1e-300", "1e-50", "1e-40", "5e-324", "1e39", "3.5e38", "1e300", "1.7976931348623157e308",
            "4294967295", "4294967296", "65536", "70000", "18446744073709551615",
            "9223372036854775807", "-9223372036854775808", "255", "256", "1", "2", "3", "0.5",
        ])
        .prop_map(String::from),
        2 => prop::num::f64::NORMAL.prop_map(|v| format!("{v:?}")),
        2 => (-1000.0f64..1000.0).prop_map(|v| format!("{v:?}")),
        1 => any::<i64>().prop_map(|v| v.to_string()),
        1 => (0u32..400).prop_map(|v| v.to_string()),
    ]
}

/// A value of another type to put in place of a value.
fn value_text() -> impl Strategy<Value = String> {
    prop::sample::select(vec![
        "\"text\"",
        "\"\"",
        "\"high-res\"",
        "\"npy\"",
        "\"class_png\"",
        "[]",
        "[1, 2]",
        "[1.0, 2.0, 3.0]",
        "[[1.0, 2.0], [3.0, 4.0]]",
        "[\"a\", 1]",
        "{ a = 1 }",
        "{}",
        "true",
        "false",
        "1979-05-27T07:32:00Z",
        "'literal'",
        "[1.0e-4, 1.0e-4, 1.0e-4, 1.0e-6, 1.0e-6]",
        "[[1, 0, 0, 0, 0, 0], [0, 1, 0, 0, 0, 0], [0, 0, 1, 0, 0, 0], [0, 0, 0, 1, 0, 0], [0, 0, 0, 0, 1, 0], [0, 0, 0, 0, 0, -1]]",
    ])
    .prop_map(String::from)
}

#[derive(Debug, Clone)]
enum Mutation {
    DeleteLine(usize),
    DuplicateLine(usize),
    ReplaceNumber(usize, String),
    ReplaceValue(usize, String),
    Truncate(usize),
    InsertBytes(usize, Vec<u8>),
}

fn mutation() -> impl Strategy<Value = Mutation> {
    let bytes = prop_oneof![
        prop::collection::vec(any::<u8>(), 1..12),
        prop::collection::vec(prop::sample::select(b"[]{}=\"'#\n.,-+0123456789e_ \t\\".to_vec()), 1..8),
    ];
    prop_oneof![
        2 => any::<usize>().prop_map(Mutation::DeleteLine),
        1 => any::<usize>().prop_map(Mutation::DuplicateLine),
        5 => (any::<usize>(), number_text()).prop_map(|(k, s)| Mutation::ReplaceNumber(k, s)),
        2 => (any::<usize>(), value_text()).prop_map(|(k, s)| Mutation::ReplaceValue(k, s)),
        1 => any::<usize>().prop_map(Mutation::Truncate),
        1 => (any::<usize>(), bytes).prop_map(|(k, b)| Mutation::InsertBytes(k, b)),
    ]
}

/// Applies a mutation; indices are taken modulo what they index.
fn apply(text: &str, m: &Mutation) -> String {
    let lines: Vec<&str> = text.split_inclusive('\n').collect();
    let pick = |k: usize| if lines.is_empty() { 0 } else { k % lines.len() };
    match m {
        Mutation::DeleteLine(k) => {
            let k = pick(*k);
            lines.iter().enumerate().filter(|(i, _)| *i != k).map(|(_, l)| *l).collect()
        }
        Mutation::DuplicateLine(k) => {
            let k = pick(*k);
            let mut out = String::new();
            for (i, l) in lines.iter().enumerate() {
                out.push_str(l);
                if i == k {
                    if !l.ends_with('\n') {
                        out.push('\n');
                    }
                    out.push_str(l);
                }
            }
            out
        }
        Mutation::ReplaceNumber(k, s) => {
            let spans = number_spans(text);
            if spans.is_empty() {
                return text.to_string();
            }
            let (a, b) = spans[k % spans.len()];
            format!("{}{s}{}", &text[..a], &text[b..])
        }
        Mutation::ReplaceValue(k, s) => {
            // `key = value  # comment` lines; the value ends at the comment.
            let assignments: Vec<usize> = lines
                .iter()
                .enumerate()
                .filter(|(_, l)| !l.trim_start().starts_with('#') && l.contains('='))
                .map(|(i, _)| i)
                .collect();
            if assignments.is_empty() {
                return text.to_string();
            }
            let target = assignments[k % assignments.len()];
            let mut out = String::new();
            for (i, l) in lines.iter().enumerate() {
                if i == target {
                    let eq = l.find('=').unwrap_or(0);
                    let comment = l[eq..].find('#').map_or(l.trim_end().len(), |c| eq + c);
                    out.push_str(&l[..=eq]);
                    out.push(' ');
                    out.push_str(s);
                    out.push(' ');
                    out.push_str(&l[comment..]);
                    if !l[comment..].ends_with('\n') {
                        out.push('\n');
                    }
                } else {
                    out.push_str(l);
                }
            }
            out
        }
        Mutation::Truncate(k) => {
            let mut at = k % (text.len() + 1);
            while !text.is_char_boundary(at) {
                at -= 1;
            }
            text[..at].to_string()
        }
        Mutation::InsertBytes(k, bytes) => {
            let mut at = k % (text.len() + 1);
            while !text.is_char_boundary(at) {
                at -= 1;
            }
            // Random bytes that are not UTF-8 become U+FFFD: the parser takes `&str`.
            format!("{}{}{}", &text[..at], String::from_utf8_lossy(bytes), &text[at..])
        }
    }
}

/// The checks on one scenario text; `builds` counts the sites built.
fn check_text(text: &str, builds: &mut usize) -> Result<(), TestCaseError> {
    let scenario = match Scenario::from_toml_str(text, "<mutated>") {
        Ok(s) => s,
        Err(e) => {
            prop_assert!(!e.to_string().trim().is_empty(), "empty error message: {:?}", e);
            return Ok(());
        }
    };
    prop_assert!(scenario.validate().is_ok(), "parsed but does not validate again");
    let cells = scenario.site.width as u64 * scenario.site.height as u64;
    if cells > 40_000 {
        return Ok(());
    }
    *builds += 1;
    // Relative raster paths resolve in the system temp dir, where none of these files is.
    let site = match Site::build(&scenario, &std::env::temp_dir()) {
        Ok(site) => site,
        Err(e) => {
            prop_assert!(!e.to_string().trim().is_empty(), "empty error message: {:?}", e);
            return Ok(());
        }
    };
    let n = site.grid.cells();
    prop_assert_eq!(site.prior.cells().len(), n);
    for (i, c) in site.prior.cells().iter().enumerate() {
        prop_assert!(
            c.mean.is_finite() && c.mean > 0.0 && c.var.is_finite() && c.var > 0.0,
            "prior cell {} is N({}, {}), not a valid Gaussian of a positive index",
            i,
            c.mean,
            c.var
        );
    }
    prop_assert_eq!(site.truth.len(), n);
    prop_assert!(site.truth.iter().all(|t| t.is_finite() && *t > 0.0), "truth not finite and > 0");
    prop_assert_eq!(site.texture.len(), n);
    prop_assert!(site.texture.iter().all(|t| t.is_finite() && *t > 0.0), "texture not finite and > 0");
    prop_assert!(site.passable.iter().all(|&p| p <= 1));
    let s = &scenario.site;
    let res = s.resolution_m;
    for (what, p) in [("rover.start_m", scenario.rover.start_m), ("rover.goal_m", scenario.rover.goal_m)] {
        let index = site.grid.index_at(p[0], p[1]);
        prop_assert!(index.is_ok(), "{} {:?} validated but is off the map", what, p);
        let index = index.unwrap_or(0);
        let guarded = s.keep_clear_m.iter().any(|k| {
            let d = ((k[0] - p[0]).powi(2) + (k[1] - p[1]).powi(2)).sqrt();
            d + 2.0 * res < s.keep_clear_radius_m
        });
        if guarded {
            prop_assert!(
                site.is_passable(index),
                "{} {:?} is inside a keep-clear disk but impassable",
                what,
                p
            );
        }
    }
    Ok(())
}

#[test]
fn small_toml_itself_builds() {
    let mut builds = 0;
    check_text(&small_toml(), &mut builds).expect("small.toml passes every check");
    assert_eq!(builds, 1);
    let s = Scenario::from_toml_str(&small_toml(), "small.toml").expect("valid");
    let site = Site::build(&s, Path::new(".")).expect("builds");
    let start = site.grid.index_at(s.rover.start_m[0], s.rover.start_m[1]).expect("in map");
    let goal = site.grid.index_at(s.rover.goal_m[0], s.rover.goal_m[1]).expect("in map");
    assert!(site.is_passable(start) && site.is_passable(goal));
}

#[test]
fn the_number_scanner_finds_the_numbers() {
    let spans = number_spans("a = 1.5e-3 # 7\nb = [-2, +3]\nc = \"x9\"\nwidth_2 = 4_000\n");
    let text = "a = 1.5e-3 # 7\nb = [-2, +3]\nc = \"x9\"\nwidth_2 = 4_000\n";
    let found: Vec<&str> = spans.iter().map(|&(a, b)| &text[a..b]).collect();
    assert_eq!(found, ["1.5e-3", "-2", "+3", "4_000"]);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 640, failure_persistence: None, ..ProptestConfig::default() })]

    /// Mutated scenario text: a clear error or a valid site, never a panic.
    #[test]
    fn mutated_scenarios_never_panic(mutations in prop::collection::vec(mutation(), 1..=4)) {
        let mut text = small_toml();
        for m in &mutations {
            text = apply(&text, m);
        }
        let mut builds = 0;
        check_text(&text, &mut builds)?;
    }

    /// One number replaced, the most common way a hand-edited file goes wrong: every
    /// number of the file gets its turn (the index is uniform over them).
    #[test]
    fn one_number_replaced_never_panics(k in any::<usize>(), s in number_text()) {
        let text = apply(&small_toml(), &Mutation::ReplaceNumber(k, s));
        let mut builds = 0;
        check_text(&text, &mut builds)?;
    }
}

/// Pinned from `one_number_replaced_never_panics`: a prior mean (or texture) that is
/// positive in f64 but rounds to 0 in f32 is refused (it would give prior cells `N(0, var)`).
#[test]
fn prior_mean_that_rounds_to_zero_in_f32_is_refused() {
    for (from, to) in [("prior_mean = 0.5 ", "prior_mean = 1e-50 "), ("texture = 0.6 ", "texture = 1e-300 ")]
    {
        let text = small_toml().replacen(from, to, 1);
        assert_ne!(text, small_toml());
        let err = Scenario::from_toml_str(&text, "t").expect_err("must be refused").to_string();
        assert!(err.contains("bedrock") && err.contains("rounds to 0"), "{err}");
    }
}
