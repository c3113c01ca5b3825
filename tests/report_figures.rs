//! `testbed run` with no argument writes `summary.json`, `report.md`,
//! `report.html` and every figure the report promises, each a well-formed SVG;
//! `testbed report DIR` redraws the same bytes from the saved results.

use std::path::Path;
use std::process::Command;

/// A small well-formedness check of an XML document: one root element named
/// `root`, balanced and properly nested tags, quoted attributes, known entities,
/// nothing but whitespace outside the root.
fn check_xml(text: &str, root: &str) -> Result<(), String> {
    let mut stack: Vec<String> = Vec::new();
    let mut roots = 0;
    let mut rest = text;
    let mut offset = 0usize;
    let err = |at: usize, msg: &str| Err(format!("byte {at}: {msg}"));
    while !rest.is_empty() {
        let Some(lt) = rest.find('<') else {
            if !stack.is_empty() {
                return err(offset, &format!("unclosed <{}>", stack.last().unwrap()));
            }
            if !rest.trim().is_empty() {
                return err(offset, "text after the root element");
            }
            break;
        };
        let text_part = &rest[..lt];
        if stack.is_empty() && !text_part.trim().is_empty() {
            return err(offset, "text outside the root element");
        }
        check_entities(text_part).map_err(|e| format!("byte {offset}: {e}"))?;
        let tag_start = offset + lt;
        rest = &rest[lt..];
        let (end_marker, skip) = if rest.starts_with("<?") {
            ("?>", true)
        } else if rest.starts_with("<!--") {
            ("-->", true)
        } else if rest.starts_with("<![CDATA[") {
            ("]]>", true)
        } else if rest.starts_with("<!") {
            (">", true)
        } else {
            (">", false)
        };
        let Some(end) = rest.find(end_marker) else {
            return err(tag_start, "unterminated markup");
        };
        let tag = &rest[1..end];
        rest = &rest[end + end_marker.len()..];
        offset = tag_start + end + end_marker.len();
        if skip {
            continue;
        }
        if let Some(name) = tag.strip_prefix('/') {
            let name = name.trim();
            match stack.pop() {
                Some(open) if open == name => {}
                Some(open) => return err(tag_start, &format!("</{name}> closes <{open}>")),
                None => return err(tag_start, &format!("</{name}> without an open tag")),
            }
            continue;
        }
        let self_closing = tag.ends_with('/');
        let body = tag.trim_end_matches('/');
        let name: String = body.chars().take_while(|c| !c.is_whitespace()).collect();
        if name.is_empty()
            || !name
                .chars()
                .all(|c| c.is_alphanumeric() || "-_:.".contains(c))
        {
            return err(tag_start, &format!("bad tag name `{name}`"));
        }
        check_attributes(&body[name.len()..])
            .map_err(|e| format!("byte {tag_start}: <{name}>: {e}"))?;
        if stack.is_empty() {
            roots += 1;
            if roots > 1 {
                return err(tag_start, "more than one root element");
            }
            if name != root {
                return err(
                    tag_start,
                    &format!("root element is <{name}>, expected <{root}>"),
                );
            }
        }
        if !self_closing {
            stack.push(name);
        }
    }
    if roots != 1 {
        return Err("no root element".into());
    }
    if let Some(open) = stack.last() {
        return Err(format!("unclosed <{open}>"));
    }
    Ok(())
}

fn check_entities(text: &str) -> Result<(), String> {
    let mut rest = text;
    while let Some(amp) = rest.find('&') {
        rest = &rest[amp + 1..];
        let semi = rest.find(';').ok_or("`&` without `;`")?;
        let ent = &rest[..semi];
        let ok = matches!(ent, "amp" | "lt" | "gt" | "quot" | "apos")
            || ent
                .strip_prefix("#x")
                .is_some_and(|h| u32::from_str_radix(h, 16).is_ok())
            || ent
                .strip_prefix('#')
                .is_some_and(|d| d.parse::<u32>().is_ok());
        if !ok {
            return Err(format!("unknown entity `&{ent};`"));
        }
        rest = &rest[semi + 1..];
    }
    Ok(())
}

fn check_attributes(mut s: &str) -> Result<(), String> {
    let mut seen = Vec::new();
    loop {
        s = s.trim_start();
        if s.is_empty() {
            return Ok(());
        }
        let eq = s
            .find('=')
            .ok_or(format!("attribute without value near `{s}`"))?;
        let name = s[..eq].trim();
        if name.is_empty() || name.contains(char::is_whitespace) {
            return Err(format!("bad attribute name `{name}`"));
        }
        if seen.contains(&name.to_string()) {
            return Err(format!("duplicate attribute `{name}`"));
        }
        seen.push(name.to_string());
        s = s[eq + 1..].trim_start();
        let q = s.chars().next().ok_or("missing attribute value")?;
        if q != '"' && q != '\'' {
            return Err(format!("unquoted value of `{name}`"));
        }
        let close = s[1..]
            .find(q)
            .ok_or(format!("unterminated value of `{name}`"))?;
        let value = &s[1..1 + close];
        if value.contains('<') {
            return Err(format!("`<` in the value of `{name}`"));
        }
        check_entities(value)?;
        s = &s[close + 2..];
    }
}

#[test]
fn xml_check_rejects_broken_documents() {
    assert!(check_xml("<svg a=\"1\"><g><line/></g></svg>", "svg").is_ok());
    assert!(check_xml("<svg><g></svg>", "svg").is_err());
    assert!(check_xml("<svg a=1></svg>", "svg").is_err());
    assert!(check_xml("<svg></svg><svg></svg>", "svg").is_err());
    assert!(check_xml("<svg>a & b</svg>", "svg").is_err());
    assert!(check_xml("<html></html>", "svg").is_err());
}

/// Figure files named in report.md (`](figures/x.svg)`).
fn promised_figures(md: &str) -> Vec<String> {
    md.match_indices("](figures/")
        .map(|(i, _)| {
            let rest = &md[i + 2..];
            rest[..rest.find(')').unwrap()].to_string()
        })
        .collect()
}

fn files_of(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut v: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
        .unwrap()
        .flatten()
        .map(|e| {
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    v.sort();
    v
}

#[test]
fn run_without_arguments_writes_the_report_and_well_formed_figures() {
    let tmp = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_testbed"))
        .arg("run")
        .current_dir(tmp.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "testbed run failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let dir = tmp.path().join("out/run");
    for f in [
        "summary.json",
        "report.md",
        "report.html",
        "groundtruth.txt",
        "provenance.json",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
    let html = std::fs::read_to_string(dir.join("report.html")).unwrap();
    let figures = promised_figures(&md);
    let mut expected = vec![
        "figures/trajectory_top.svg".to_string(),
        "figures/trajectory_height.svg".to_string(),
        "figures/nees.svg".to_string(),
        "figures/cost_time.svg".to_string(),
        "figures/cost_keyframes.svg".to_string(),
    ];
    for id in ["msckf", "full_loops", "schmidt", "exact_keyframes"] {
        expected.push(format!("figures/error_{id}.svg"));
        assert!(
            md.contains(&format!("`{id}`")),
            "report.md has no row for {id}"
        );
        assert!(dir.join(format!("traces/run_00000_{id}.csv")).is_file());
    }
    for e in &expected {
        assert!(
            figures.contains(e),
            "report.md does not show {e}; it shows {figures:?}"
        );
    }
    for f in &figures {
        let path = dir.join(f);
        let svg = std::fs::read_to_string(&path).unwrap_or_else(|e| {
            panic!(
                "{}: promised by report.md but unreadable: {e}",
                path.display()
            )
        });
        check_xml(&svg, "svg")
            .unwrap_or_else(|e| panic!("{}: not a well-formed SVG: {e}", path.display()));
        assert!(
            svg.contains("<polyline") || svg.contains("<circle"),
            "{f}: no data drawn"
        );
        assert!(svg.len() < 1_500_000, "{f}: {} bytes", svg.len());
    }
    // The HTML is self-contained: every figure inline, nothing fetched.
    assert_eq!(html.matches("<figure id=").count(), figures.len());
    for chunk in html.split("<figure id=").skip(1) {
        let start = chunk.find("<svg").expect("figure holds an inline svg");
        let end = chunk.find("</svg>").expect("svg closed") + "</svg>".len();
        check_xml(&chunk[start..end], "svg").unwrap();
    }
    assert!(
        !html.contains(" src=") && !html.contains("<link"),
        "report.html refers to other files"
    );
    for needle in [
        "Table I",
        "1.626",
        "0.122",
        "Reproduce",
        "testbed report",
        "Scenario and seeds",
    ] {
        assert!(md.contains(needle), "report.md lacks `{needle}`");
    }

    // Redrawing from the saved results gives the same bytes.
    let before_md = md.clone();
    let before_figs = files_of(&dir.join("figures"));
    let out = Command::new(env!("CARGO_BIN_EXE_testbed"))
        .args(["report", "out/run"])
        .current_dir(tmp.path())
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        std::fs::read_to_string(dir.join("report.md")).unwrap(),
        before_md
    );
    assert_eq!(
        std::fs::read_to_string(dir.join("report.html")).unwrap(),
        html
    );
    assert!(
        files_of(&dir.join("figures")) == before_figs,
        "figures differ after testbed report"
    );
}
