//! Provides the report being written: Markdown and HTML side by side, with tables, embedded
//! plots and images, and the CSV files next to them.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use base64::Engine as _;

use crate::cli::CliError;
use crate::film::{output, Framebuffer};

/// The report being written: Markdown and HTML side by side.
pub(super) struct Report {
    /// The report directory.
    pub dir: PathBuf,
    /// The Markdown text.
    pub md: String,
    /// The HTML text.
    pub html: String,
}

impl Report {
    /// A report in `dir` titled `title`: the Markdown heading and the HTML head written.
    pub(super) fn new(dir: PathBuf, title: &str) -> Report {
        let mut rep = Report {
            dir,
            md: String::new(),
            html: String::new(),
        };
        let _ = writeln!(rep.md, "# {title}\n");
        let _ = writeln!(
            rep.html,
            "<!DOCTYPE html><html><head><meta charset=\"utf-8\"><title>{}</title><style>\
             body{{font-family:sans-serif;max-width:1100px;margin:2em auto;}}\
             table{{border-collapse:collapse;margin:1em 0}}td,th{{border:1px solid #999;padding:3px 8px;text-align:right}}\
             figure{{display:inline-block;margin:6px}}img{{max-width:100%;image-rendering:pixelated}}\
             .row img{{width:256px}}</style></head><body><h1>{}</h1>",
            esc(title),
            esc(title)
        );
        rep
    }

    /// Closes the HTML and writes report.md and report.html; returns the HTML's path.
    pub(super) fn finish(mut self) -> Result<PathBuf, CliError> {
        self.html.push_str("</body></html>\n");
        output::write_text(&self.dir.join("report.md"), &self.md).map_err(CliError::runtime)?;
        let html = self.dir.join("report.html");
        output::write_text(&html, &self.html).map_err(CliError::runtime)?;
        Ok(html)
    }

    /// A section made of rows: the paragraph `intro`, the table under `header`, the CSV file
    /// (name, header) and the images.
    pub(super) fn rows(
        &mut self,
        intro: &str,
        header: &[&str],
        (csv_name, csv_header): (&str, &str),
        rows: &Rows,
    ) -> Result<(), CliError> {
        self.csv(csv_name, csv_header, &rows.csv)?;
        self.para(intro);
        self.table(header, &rows.table);
        self.pngs(&rows.images)
    }

    /// Writes `fb` as the PNG file `file` in the report directory.
    pub(super) fn write_png(&self, file: &str, fb: &Framebuffer) -> Result<(), CliError> {
        output::write_png(&self.dir.join(file), fb).map_err(CliError::runtime)
    }

    /// Writes `rows` under `header` as the CSV file `name` in the report directory.
    pub(super) fn csv(&self, name: &str, header: &str, rows: &[String]) -> Result<(), CliError> {
        write_csv(&self.dir, name, header, rows)
    }

    /// A section heading.
    pub(super) fn heading(&mut self, text: &str) {
        let _ = writeln!(self.md, "\n## {text}\n");
        let _ = writeln!(self.html, "<h2>{}</h2>", esc(text));
    }
    /// A paragraph.
    pub(super) fn para(&mut self, text: &str) {
        let _ = writeln!(self.md, "{text}\n");
        let _ = writeln!(self.html, "<p>{}</p>", esc(text));
    }
    /// A table of `rows` under `header`.
    pub(super) fn table(&mut self, header: &[&str], rows: &[Vec<String>]) {
        let _ = writeln!(self.md, "| {} |", header.join(" | "));
        let _ = writeln!(self.md, "|{}", "---|".repeat(header.len()));
        for r in rows {
            let _ = writeln!(self.md, "| {} |", r.join(" | "));
        }
        self.md.push('\n');
        self.html.push_str("<table><tr>");
        for h in header {
            let _ = write!(self.html, "<th>{}</th>", esc(h));
        }
        self.html.push_str("</tr>");
        for r in rows {
            self.html.push_str("<tr>");
            for c in r {
                let _ = write!(self.html, "<td>{}</td>", esc(c));
            }
            self.html.push_str("</tr>");
        }
        self.html.push_str("</table>\n");
    }
    /// Writes the plot `svg` as the file `name` and embeds it.
    pub(super) fn svg(&mut self, name: &str, svg: &str, alt: &str) -> Result<(), CliError> {
        output::write_text(&self.dir.join(name), svg).map_err(CliError::runtime)?;
        let _ = writeln!(self.md, "![{alt}]({name})\n");
        let data = base64::engine::general_purpose::STANDARD.encode(svg.as_bytes());
        let _ = writeln!(
            self.html,
            "<figure><img alt=\"{}\" src=\"data:image/svg+xml;base64,{data}\"><figcaption>{}</figcaption></figure>",
            esc(alt),
            esc(alt)
        );
        Ok(())
    }
    /// Embeds PNG files (already written into the report directory) side by side.
    pub(super) fn pngs(&mut self, items: &[(String, String)]) -> Result<(), CliError> {
        self.html.push_str("<div class=\"row\">");
        for (file, caption) in items {
            let bytes = std::fs::read(self.dir.join(file))
                .map_err(|e| CliError::runtime(format!("{file}: {e}")))?;
            let data = base64::engine::general_purpose::STANDARD.encode(&bytes);
            let _ = write!(
                self.html,
                "<figure><img alt=\"{}\" src=\"data:image/png;base64,{data}\"><figcaption>{}</figcaption></figure>",
                esc(caption),
                esc(caption)
            );
            let _ = write!(self.md, "![{caption}]({file}) ");
        }
        self.html.push_str("</div>\n");
        self.md.push_str("\n\n");
        Ok(())
    }
}

/// `s` escaped for HTML text and attributes.
fn esc(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

/// Writes `rows` under `header` as the CSV file `name` in `dir`.
fn write_csv(dir: &Path, name: &str, header: &str, rows: &[String]) -> Result<(), CliError> {
    let mut text = format!("{header}\n");
    for r in rows {
        text.push_str(r);
        text.push('\n');
    }
    output::write_text(&dir.join(name), &text).map_err(CliError::runtime)
}

/// What a section of rows collects: table rows, the matching CSV rows, and captioned images.
#[derive(Default)]
pub(super) struct Rows {
    /// Table rows.
    pub table: Vec<Vec<String>>,
    /// CSV rows.
    pub csv: Vec<String>,
    /// (PNG file in the report directory, caption).
    pub images: Vec<(String, String)>,
}
