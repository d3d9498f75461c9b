//! The `index.html` a command writes beside its outputs: what it found (a few facts), its
//! pictures (each linking to the full-size file), its 3D views ([`crate::viewer`]) and links
//! to every output file. One self-contained folder that opens offline.

use crate::viewer::escape;

/// One picture of a report: the PNG's file name beside the page and what it shows.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReportPicture {
    /// File name (relative to the page).
    pub file: String,
    /// Caption.
    pub caption: String,
}

/// The page: `title`, the `facts` as a two-column table (a value's line breaks kept) beside
/// the first view (so the view is in sight when the page opens), the `pictures` (shown 380 px wide,
/// linked full size), the `views` (`(heading, fragment)` from
/// [`crate::viewer::viewer_fragment`]) and a list of `files` linked by name.
pub fn report_page(
    title: &str,
    facts: &[(String, String)],
    pictures: &[ReportPicture],
    views: &[(String, String)],
    files: &[String],
) -> String {
    let mut body = String::new();
    let mut table = String::new();
    if !facts.is_empty() {
        table.push_str("<table class=\"facts\">\n");
        for (k, v) in facts {
            // A value of several lines (a 4 x 4 matrix, a table of views) keeps its rows
            // whole, in a fixed-width font, scrolling sideways rather than wrapping.
            let class = if v.contains('\n') {
                " class=\"rows\""
            } else {
                ""
            };
            table.push_str(&format!(
                "<tr><th>{}</th><td{class}>{}</td></tr>\n",
                escape(k),
                escape(v)
            ));
        }
        table.push_str("</table>\n");
    }
    let view_html = |(heading, fragment): &(String, String)| {
        let mut h = String::new();
        if !heading.is_empty() {
            h.push_str(&format!("<h2>{}</h2>\n", escape(heading)));
        }
        h.push_str(fragment);
        h
    };
    match views.split_first() {
        // The facts beside the first view, so the view is in sight when the page opens
        // however many facts there are.
        Some((first, rest)) if !table.is_empty() => {
            body.push_str(&format!(
                "<div class=\"summary\"><div class=\"summary-facts\">\n{table}</div><div class=\"summary-view\">\n{}</div></div>\n",
                view_html(first)
            ));
            for v in rest {
                body.push_str(&view_html(v));
            }
        }
        _ => {
            body.push_str(&table);
            for v in views {
                body.push_str(&view_html(v));
            }
        }
    }
    if !pictures.is_empty() {
        body.push_str("<h2>Pictures</h2>\n<div class=\"pictures\">\n");
        for p in pictures {
            let f = escape(&p.file);
            body.push_str(&format!(
                "<figure><a href=\"{f}\"><img src=\"{f}\" width=\"380\" alt=\"{c}\"></a><figcaption>{c} (<a href=\"{f}\">full size</a>)</figcaption></figure>\n",
                c = escape(&p.caption)
            ));
        }
        body.push_str("</div>\n");
    }
    if !files.is_empty() {
        body.push_str("<h2>Files</h2>\n<ul>\n");
        for f in files {
            let f = escape(f);
            body.push_str(&format!("<li><a href=\"{f}\">{f}</a></li>\n"));
        }
        body.push_str("</ul>\n");
    }
    let head = if views.is_empty() {
        ""
    } else {
        crate::viewer::VIEWER_HEAD
    };
    let scripts = if views.is_empty() {
        ""
    } else {
        crate::viewer::VIEWER_SCRIPTS
    };
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{t}</title>\n{head}<style>body{{font-family:sans-serif;max-width:1400px;margin:1em auto;color:#222}}table.facts{{font-size:90%}}table.facts th{{text-align:left;vertical-align:top;padding-right:1em;font-weight:normal;color:#555}}table.facts th{{min-width:6em}}table.facts td{{white-space:pre-wrap;overflow-wrap:anywhere}}table.facts td.rows{{white-space:pre;overflow-wrap:normal;font-family:monospace;font-size:90%;overflow-x:auto;display:block;max-width:100%}}div.summary{{display:flex;gap:1.5em;align-items:flex-start}}div.summary-facts{{flex:0 1 420px;min-width:220px}}div.summary-view{{flex:1 1 560px;min-width:280px}}div.summary-view h2{{margin-top:0}}div.pictures{{display:flex;flex-wrap:wrap;gap:1em}}figure{{margin:0}}figcaption{{font-size:90%;color:#444;max-width:380px}}</style></head><body>\n<h1>{t}</h1>\n{body}{scripts}</body></html>\n",
        t = escape(title)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pages_escape_and_link_pictures_full_size() {
        let html = report_page(
            "a <b> & c",
            &[
                ("object".into(), "\"x\"".into()),
                ("pose".into(), "[1 0]\n[0 1]".into()),
            ],
            &[ReportPicture {
                file: "p q.png".into(),
                caption: "<pic>".into(),
            }],
            &[("3D".into(), "<div class=\"marr-viewer\"></div>".into())],
            &["out.json".into()],
        );
        assert!(html.contains("<title>a &lt;b&gt; &amp; c</title>"));
        assert!(html.contains("<td>&quot;x&quot;</td>"));
        assert!(
            html.contains("<td class=\"rows\">[1 0]\n[0 1]</td>"),
            "values of several lines keep their rows"
        );
        assert!(html.contains("<a href=\"p q.png\"><img src=\"p q.png\""));
        assert!(html.contains("alt=\"&lt;pic&gt;\""));
        assert!(
            html.contains("<div class=\"marr-viewer\"></div>"),
            "fragments stay raw"
        );
        assert!(
            html.contains("three-viewer.js"),
            "a page with views loads the viewer"
        );
        assert!(html.contains("<a href=\"out.json\">out.json</a>"));
        let plain = report_page("t", &[], &[], &[], &[]);
        assert!(!plain.contains("three-viewer.js"));
    }
}
