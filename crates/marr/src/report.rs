//! A self-contained HTML report: headings, paragraphs, tables, pictures referenced by
//! relative path (each a link to itself at full size) and interactive 3D views
//! ([`HtmlReport::viewer`]), so the report directory can be zipped, served or opened
//! offline as it is.

/// An HTML document under construction.
#[derive(Debug, Clone, Default)]
pub struct HtmlReport {
    title: String,
    body: String,
    /// Whether a 3D view was added (the page then loads the viewer's scripts).
    has_viewer: bool,
}

/// Escapes `&`, `<`, `>` and `"` for HTML text and attributes.
pub fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

impl HtmlReport {
    /// A report with a page title.
    pub fn new(title: &str) -> Self {
        Self {
            title: title.to_string(),
            body: String::new(),
            has_viewer: false,
        }
    }

    /// Adds a section heading.
    pub fn heading(&mut self, text: &str) -> &mut Self {
        self.body.push_str(&format!("<h2>{}</h2>\n", escape(text)));
        self
    }

    /// Adds a paragraph of text.
    pub fn paragraph(&mut self, text: &str) -> &mut Self {
        self.body.push_str(&format!("<p>{}</p>\n", escape(text)));
        self
    }

    /// Adds a table with a header row.
    pub fn table(&mut self, header: &[&str], rows: &[Vec<String>]) -> &mut Self {
        self.body.push_str("<table>\n<tr>");
        for h in header {
            self.body.push_str(&format!("<th>{}</th>", escape(h)));
        }
        self.body.push_str("</tr>\n");
        for r in rows {
            self.body.push_str("<tr>");
            for c in r {
                self.body.push_str(&format!("<td>{}</td>", escape(c)));
            }
            self.body.push_str("</tr>\n");
        }
        self.body.push_str("</table>\n");
        self
    }

    /// Adds an interactive 3D view: a fragment from
    /// [`crate::pipelines::view::view_files`] (its data script and the viewer's assets must
    /// be written beside the report); the page then loads the viewer's scripts.
    pub fn viewer(&mut self, fragment: &str) -> &mut Self {
        self.body.push_str(fragment);
        self.has_viewer = true;
        self
    }

    /// Adds a row of captioned pictures (paths relative to the report file), each a link
    /// to the picture at full size.
    pub fn figures(&mut self, figs: &[(&str, &str)]) -> &mut Self {
        self.body.push_str("<div class=\"figs\">\n");
        for (src, caption) in figs {
            self.body.push_str(&format!(
                "<figure><a href=\"{}\"><img src=\"{}\" alt=\"{}\"></a><figcaption>{}</figcaption></figure>\n",
                escape(src),
                escape(src),
                escape(caption),
                escape(caption)
            ));
        }
        self.body.push_str("</div>\n");
        self
    }

    /// The finished page.
    pub fn render(&self) -> String {
        let (head, scripts) = if self.has_viewer {
            (
                crate::render::viewer::VIEWER_HEAD,
                crate::render::viewer::VIEWER_SCRIPTS,
            )
        } else {
            ("", "")
        };
        format!(
            "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{t}</title>\n{head}<style>\
body{{font-family:sans-serif;max-width:1200px;margin:2em auto;color:#222}}\
table{{border-collapse:collapse;margin:1em 0}}td,th{{border:1px solid #bbb;padding:4px 8px;text-align:right}}\
th{{background:#eee}}.figs{{display:flex;flex-wrap:wrap;gap:12px}}figure{{margin:0}}\
img{{max-width:380px;image-rendering:pixelated;border:1px solid #ccc}}figcaption{{font-size:90%;text-align:center}}\
</style></head><body>\n<h1>{t}</h1>\n{b}{scripts}</body></html>\n",
            t = escape(&self.title),
            b = self.body
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escapes_and_renders() {
        let mut r = HtmlReport::new("a <b>");
        r.table(&["x"], &[vec!["1 & 2".into()]])
            .figures(&[("k.png", "K")]);
        let html = r.render();
        assert!(html.contains("a &lt;b&gt;"));
        assert!(html.contains("1 &amp; 2"));
        assert!(html.contains("<a href=\"k.png\"><img src=\"k.png\""));
        assert!(
            !html.contains("marr-viewer.js"),
            "no viewer scripts without a view"
        );
        r.viewer("<div class=\"marr-viewer\" data-scene=\"v\"></div>");
        let html = r.render();
        assert!(html.contains("<script src=\"marr-viewer.js\"></script>"));
        assert!(html.find("data-errors").unwrap() < html.find("<body>").unwrap());
    }
}
