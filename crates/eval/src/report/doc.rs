//! A minimal document model rendered to Markdown and to self-contained HTML.

use std::fmt::Write as _;

use super::Figure;

/// One table row; paper rows are styled apart from ours.
#[derive(Clone, Debug, PartialEq)]
pub struct Row {
    /// Cell texts (plain text).
    pub cells: Vec<String>,
    /// True for the paper's printed numbers (grey, italic in HTML; `paper` in Markdown).
    pub paper: bool,
}

/// One block of the report.
#[derive(Clone, Debug, PartialEq)]
#[non_exhaustive]
pub enum Block {
    /// A heading of level 2 or 3, with its text.
    Heading(u8, String),
    /// A paragraph of plain text.
    Para(String),
    /// A highlighted warning (quick mode, synthetic data).
    Banner(String),
    /// A table: header cells and rows; the first `left` columns are left-aligned text, the
    /// rest right-aligned numbers.
    Table {
        /// Header cells.
        head: Vec<String>,
        /// Rows.
        rows: Vec<Row>,
        /// Number of leading text columns.
        left: usize,
    },
    /// A figure, by its index in the report's figure list.
    Figure(usize),
    /// Preformatted lines (commands).
    Code(Vec<String>),
    /// A bulleted list of plain-text items.
    List(Vec<String>),
    /// Secondary material folded away in HTML (`<details>`, opened by a click) and shown
    /// after a bold line in Markdown: keeps wide tables' less-read columns out of the way
    /// without dropping any number.
    Details {
        /// The always-visible line (`<summary>`).
        summary: String,
        /// The folded blocks.
        blocks: Vec<Block>,
    },
}

fn md_cell(s: &str) -> String {
    s.replace('|', "\\|").replace('\n', " ")
}

/// Renders the blocks as GitHub-flavoured Markdown; figures link to `figures/<file>`.
pub(crate) fn to_markdown(title: &str, blocks: &[Block], figures: &[Figure]) -> String {
    let mut s = format!("# {title}\n");
    for b in blocks {
        md_block(&mut s, b, figures);
    }
    s
}

fn md_block(s: &mut String, b: &Block, figures: &[Figure]) {
    s.push('\n');
    match b {
        Block::Heading(level, text) => {
            let _ = writeln!(s, "{} {text}", "#".repeat(*level as usize));
        }
        Block::Para(text) => {
            let _ = writeln!(s, "{text}");
        }
        Block::Banner(text) => {
            let _ = writeln!(s, "> **{text}**");
        }
        Block::Table { head, rows, left } => {
            let _ = writeln!(
                s,
                "| {} |",
                head.iter()
                    .map(|h| md_cell(h))
                    .collect::<Vec<_>>()
                    .join(" | ")
            );
            let aligns: Vec<&str> = (0..head.len())
                .map(|i| if i < *left { ":--" } else { "--:" })
                .collect();
            let _ = writeln!(s, "|{}|", aligns.join("|"));
            for r in rows {
                let cells: Vec<String> = r
                    .cells
                    .iter()
                    .map(|c| {
                        if r.paper && !c.is_empty() {
                            format!("*{}*", md_cell(c))
                        } else {
                            md_cell(c)
                        }
                    })
                    .collect();
                let _ = writeln!(s, "| {} |", cells.join(" | "));
            }
        }
        Block::Figure(i) => {
            if let Some(f) = figures.get(*i) {
                let _ = writeln!(s, "![{}](figures/{})\n", md_cell(&f.caption), f.file);
                let _ = writeln!(s, "*{}*", f.caption);
            } else {
                let _ = writeln!(s, "(figure {i})");
            }
        }
        Block::Code(lines) => {
            let _ = writeln!(s, "```sh\n{}\n```", lines.join("\n"));
        }
        Block::List(items) => {
            for it in items {
                let _ = writeln!(s, "- {it}");
            }
        }
        Block::Details { summary, blocks } => {
            let _ = writeln!(s, "**{summary}**");
            for inner in blocks {
                md_block(s, inner, figures);
            }
        }
    }
}

fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            _ => o.push(c),
        }
    }
    o
}

/// The anchor of a heading: lower-case ASCII letters and digits, runs of others become `-`.
pub(crate) fn slug(s: &str) -> String {
    let mut o = String::new();
    for c in s.chars() {
        if c.is_ascii_alphanumeric() {
            o.push(c.to_ascii_lowercase());
        } else if !o.ends_with('-') && !o.is_empty() {
            o.push('-');
        }
    }
    o.trim_end_matches('-').to_string()
}

/// Standard base64 (RFC 4648, with padding), for embedding SVGs as `data:` URIs.
pub(crate) fn base64(bytes: &[u8]) -> String {
    const T: &[u8; 64] = b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
    let mut o = String::with_capacity(bytes.len().div_ceil(3) * 4);
    for ch in bytes.chunks(3) {
        let b = [ch[0], *ch.get(1).unwrap_or(&0), *ch.get(2).unwrap_or(&0)];
        let n = (u32::from(b[0]) << 16) | (u32::from(b[1]) << 8) | u32::from(b[2]);
        o.push(T[(n >> 18) as usize & 63] as char);
        o.push(T[(n >> 12) as usize & 63] as char);
        o.push(if ch.len() > 1 {
            T[(n >> 6) as usize & 63] as char
        } else {
            '='
        });
        o.push(if ch.len() > 2 {
            T[n as usize & 63] as char
        } else {
            '='
        });
    }
    o
}

/// Longer than this, a cell in a number column is prose (a note, a list of failures) and
/// wraps like text, so that one long cell cannot widen its table past the page.
const LONG_CELL: usize = 40;

/// The class of a cell in a number column: `num` (right-aligned, one line) or, for long
/// prose, `num long` (left-aligned, wrapping).
fn num_class(cell: &str) -> &'static str {
    if cell.chars().count() > LONG_CELL {
        "num long"
    } else {
        "num"
    }
}

const CSS: &str = "\
body{font-family:-apple-system,'Segoe UI',Helvetica,Arial,sans-serif;margin:0;color:#1d1d1f;\
background:#fafafa;line-height:1.45}\
main{max-width:1150px;margin:0 auto;padding:24px 32px 64px;background:#fff}\
h1{font-size:1.7em;margin:0.2em 0 0.6em}\
h2{font-size:1.35em;margin-top:1.8em;border-bottom:1px solid #ddd;padding-bottom:4px}\
h3{font-size:1.1em;margin-top:1.4em}\
table{border-collapse:collapse;margin:10px 0 6px;font-size:0.85em}\
th,td{border:1px solid #d0d0d0;padding:3px 6px}\
th{background:#f0f0f0;white-space:normal;vertical-align:bottom;max-width:110px}\
td.num{text-align:right;font-variant-numeric:tabular-nums;white-space:nowrap}\
td.long{text-align:left;white-space:normal;min-width:14em}\
\
details{margin:4px 0 10px}summary{cursor:pointer;font-size:0.9em;color:#333}\
tr.paper td{color:#666;font-style:italic;background:#f7f7f7}\
tr.ours td{background:#fff}\
.banner{background:#fff4ce;border:1px solid #e0b400;padding:6px 10px;margin:8px 0;\
font-weight:600;border-radius:3px}\
figure{margin:14px 0}\
figure img{max-width:100%;border:1px solid #e4e4e4}\
figcaption{font-size:0.88em;color:#444;margin-top:4px}\
pre{background:#f4f4f4;padding:8px 10px;overflow-x:auto;font-size:0.88em}\
nav{font-size:0.9em;background:#f7f7f7;padding:6px 12px;border:1px solid #e4e4e4}\
nav ul{margin:4px 0;padding-left:20px;columns:2}\
.tablewrap{overflow-x:auto}\
";

/// Renders the blocks as one HTML page with inline CSS and the figures embedded as `data:`
/// URIs: it opens from anywhere, without network or neighbouring files.
pub(crate) fn to_html(title: &str, blocks: &[Block], figures: &[Figure]) -> String {
    let mut s = String::new();
    let _ = write!(
        s,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <title>{}</title>\n<style>{CSS}</style>\n</head>\n<body>\n<main>\n<h1>{}</h1>\n",
        esc(title),
        esc(title)
    );
    let toc: Vec<&String> = blocks
        .iter()
        .filter_map(|b| match b {
            Block::Heading(2, t) => Some(t),
            _ => None,
        })
        .collect();
    if !toc.is_empty() {
        s.push_str("<nav><strong>Contents</strong><ul>\n");
        for t in toc {
            let _ = writeln!(s, "<li><a href=\"#{}\">{}</a></li>", slug(t), esc(t));
        }
        s.push_str("</ul></nav>\n");
    }
    for b in blocks {
        html_block(&mut s, b, figures);
    }
    s.push_str("</main>\n</body>\n</html>\n");
    s
}

fn html_block(s: &mut String, b: &Block, figures: &[Figure]) {
    match b {
        Block::Heading(level, text) => {
            let _ = writeln!(
                s,
                "<h{level} id=\"{}\">{}</h{level}>",
                slug(text),
                esc(text)
            );
        }
        Block::Para(text) => {
            let _ = writeln!(s, "<p>{}</p>", esc(text));
        }
        Block::Banner(text) => {
            let _ = writeln!(s, "<div class=\"banner\">{}</div>", esc(text));
        }
        Block::Table { head, rows, left } => {
            s.push_str("<div class=\"tablewrap\"><table>\n<thead><tr>");
            for h in head {
                let _ = write!(s, "<th>{}</th>", esc(h));
            }
            s.push_str("</tr></thead>\n<tbody>\n");
            for r in rows {
                let _ = write!(
                    s,
                    "<tr class=\"{}\">",
                    if r.paper { "paper" } else { "ours" }
                );
                for (i, c) in r.cells.iter().enumerate() {
                    if i < *left {
                        let _ = write!(s, "<td>{}</td>", esc(c));
                    } else {
                        let _ = write!(s, "<td class=\"{}\">{}</td>", num_class(c), esc(c));
                    }
                }
                s.push_str("</tr>\n");
            }
            s.push_str("</tbody></table></div>\n");
        }
        Block::Figure(i) => {
            if let Some(f) = figures.get(*i) {
                let _ = writeln!(
                    s,
                    "<figure><img alt=\"{}\" src=\"data:image/svg+xml;base64,{}\">\
                         <figcaption>{}</figcaption></figure>",
                    esc(&f.file),
                    base64(f.svg.as_bytes()),
                    esc(&f.caption)
                );
            }
        }
        Block::Code(lines) => {
            let _ = writeln!(s, "<pre><code>{}</code></pre>", esc(&lines.join("\n")));
        }
        Block::List(items) => {
            s.push_str("<ul>\n");
            for it in items {
                let _ = writeln!(s, "<li>{}</li>", esc(it));
            }
            s.push_str("</ul>\n");
        }
        Block::Details { summary, blocks } => {
            let _ = writeln!(s, "<details><summary>{}</summary>", esc(summary));
            for inner in blocks {
                html_block(s, inner, figures);
            }
            s.push_str("</details>\n");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn base64_matches_rfc4648_vectors() {
        for (i, o) in [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ] {
            assert_eq!(base64(i.as_bytes()), o, "{i}");
        }
    }

    #[test]
    fn slugs_and_escapes() {
        assert_eq!(slug("Table 1 (RQ1): accuracy"), "table-1-rq1-accuracy");
        assert_eq!(
            esc("<a href=\"x\">&</a>"),
            "&lt;a href=&quot;x&quot;&gt;&amp;&lt;/a&gt;"
        );
        assert_eq!(md_cell("a|b"), "a\\|b");
    }

    #[test]
    fn long_prose_in_a_number_column_wraps() {
        let blocks = vec![Block::Table {
            head: vec!["a".into(), "n".into(), "note".into()],
            rows: vec![Row {
                cells: vec![
                    "x".into(),
                    "37 (74.0% [60.4, 84.1]) (retry:2)".into(),
                    "1 held-out successful end windows cannot bound the rate".into(),
                ],
                paper: false,
            }],
            left: 1,
        }];
        let html = to_html("t", &blocks, &[]);
        assert!(html.contains("<td class=\"num\">37 (74.0%"), "{html}");
        assert!(html.contains("<td class=\"num long\">1 held-out"), "{html}");
    }

    #[test]
    fn details_fold_in_html_and_follow_a_bold_line_in_markdown() {
        let blocks = vec![Block::Details {
            summary: "Counts".into(),
            blocks: vec![Block::Para("inner".into())],
        }];
        let html = to_html("t", &blocks, &[]);
        assert!(html.contains("<details><summary>Counts</summary>\n<p>inner</p>\n</details>"));
        let md = to_markdown("t", &blocks, &[]);
        assert!(md.contains("**Counts**\n\ninner\n"), "{md}");
    }

    #[test]
    fn html_escapes_text_from_results() {
        let blocks = vec![Block::Para("<script>alert(1)</script>".into())];
        let html = to_html("t", &blocks, &[]);
        assert!(!html.contains("<script>"));
    }
}
