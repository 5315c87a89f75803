"""report.html: report.md as a page a person opens, with the plots and the animations.

The page is the Markdown report converted by the small converter below (headings,
paragraphs, lists, tables, images, links, emphasis and code: the subset report.md uses),
plus an animation section. Its CSS is inline, its images and animations are relative
links to files beside it, and it makes no request outside its folder.
"""

from __future__ import annotations

import html
import re
from pathlib import Path

from taskspace_fsmc.io import atomic_write_text

CSS = """
body { font-family: system-ui, -apple-system, "Segoe UI", sans-serif; line-height: 1.5;
       color: #1d1d1f; max-width: 1000px; margin: 0 auto; padding: 1.5rem; }
h1 { font-size: 1.7rem; border-bottom: 2px solid #ddd; padding-bottom: .3rem; }
h2 { font-size: 1.3rem; margin-top: 2.2rem; border-bottom: 1px solid #eee; }
table { border-collapse: collapse; margin: 1rem 0; font-size: .92rem; }
th, td { border: 1px solid #ccc; padding: .25rem .6rem; text-align: left; }
th { background: #f3f3f3; }
figure { margin: 1rem 0; }
figure img { max-width: 100%; height: auto; border: 1px solid #eee; }
figcaption { font-size: .85rem; color: #555; }
code { background: #f4f4f4; padding: 0 .2rem; border-radius: 3px; }
.animation iframe { width: 100%; height: 420px; border: 1px solid #ccc; }
"""

_IMAGE = re.compile(r"^!\[([^\]]*)\]\(([^)\s]+)\)$")


def _inline(text: str) -> str:
    """Escape, then code spans, links, bold and italics."""
    parts = re.split(r"(`[^`]+`)", text)
    out = []
    for part in parts:
        if part.startswith("`") and part.endswith("`") and len(part) > 1:
            out.append(f"<code>{html.escape(part[1:-1])}</code>")
            continue
        s = html.escape(part, quote=False)
        s = re.sub(r"\[([^\]]+)\]\(([^)\s]+)\)",
                   lambda m: f'<a href="{html.escape(m.group(2))}">{m.group(1)}</a>', s)
        s = re.sub(r"\*\*(.+?)\*\*", r"<strong>\1</strong>", s)
        s = re.sub(r"(?<![\w*])\*(?!\s)(.+?)(?<!\s)\*(?![\w*])", r"<em>\1</em>", s)
        out.append(s)
    return "".join(out)


def markdown_to_html(text: str) -> str:
    """Convert the Markdown subset of report.md to HTML (block by block)."""
    lines = text.splitlines()
    out: list[str] = []
    i = 0
    while i < len(lines):
        line = lines[i].rstrip()
        if not line.strip():
            i += 1
            continue
        heading = re.match(r"^(#{1,6})\s+(.*)$", line)
        if heading:
            level = len(heading.group(1))
            out.append(f"<h{level}>{_inline(heading.group(2))}</h{level}>")
            i += 1
        elif _IMAGE.match(line.strip()):
            while i < len(lines) and _IMAGE.match(lines[i].strip()):
                image = _IMAGE.match(lines[i].strip())
                assert image is not None  # the loop condition matched it
                alt, src = image.groups()
                out.append(f'<figure><img src="{html.escape(src)}" alt="{html.escape(alt)}" '
                           f'loading="lazy"><figcaption>{html.escape(alt)}</figcaption>'
                           "</figure>")
                i += 1
        elif line.lstrip().startswith("|"):
            rows = []
            while i < len(lines) and lines[i].lstrip().startswith("|"):
                rows.append([c.strip() for c in lines[i].strip().strip("|").split("|")])
                i += 1
            out.append(_table(rows))
        elif re.match(r"^\s*[-*]\s+", line):
            items: list[str] = []
            while i < len(lines) and lines[i].strip():
                if re.match(r"^\s*[-*]\s+", lines[i]):
                    items.append(re.sub(r"^\s*[-*]\s+", "", lines[i]).strip())
                else:  # continuation of the previous item
                    items[-1] += " " + lines[i].strip()
                i += 1
            out.append("<ul>" + "".join(f"<li>{_inline(it)}</li>" for it in items) + "</ul>")
        else:
            para = []
            while (i < len(lines) and lines[i].strip() and not lines[i].startswith("#")
                   and not lines[i].lstrip().startswith("|")
                   and not _IMAGE.match(lines[i].strip())):
                para.append(lines[i].strip())
                i += 1
            out.append(f"<p>{_inline(' '.join(para))}</p>")
    return "\n".join(out)


def _table(rows: list[list[str]]) -> str:
    if len(rows) >= 2 and all(re.fullmatch(r":?-{3,}:?", c) for c in rows[1]):
        head, body = rows[0], rows[2:]
    else:
        head, body = None, rows
    parts = ["<table>"]
    if head:
        parts.append("<thead><tr>" + "".join(f"<th>{_inline(c)}</th>" for c in head)
                     + "</tr></thead>")
    parts.append("<tbody>" + "".join(
        "<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in row) + "</tr>" for row in body)
        + "</tbody></table>")
    return "".join(parts)


def _animation_section(summary: dict, animations: dict[str, str], embed: bool) -> str:
    if not animations:
        return ""
    steps = summary.get("steps", {})
    parts = ["<h2>Animations</h2>",
             "<p>Each step's run, drawn by meshcat (drag to orbit, scroll to zoom; Open "
             "Controls &rarr; Animations to play, pause or seek). The desired path is black, "
             "the actual path red. Each also opens on its own.</p>"]
    for key, name in animations.items():
        title = html.escape(steps.get(key, {}).get("title", key))
        src = html.escape(name)
        parts.append(f'<div class="animation"><h3>{title}</h3>'
                     f'<p><a href="{src}">{src}</a></p>')
        if embed:
            parts.append(f'<iframe src="{src}" title="{title}" loading="lazy"></iframe>')
        parts.append("</div>")
    return "\n".join(parts)


def _extra_figures(body: str, figures: dict[str, str]) -> str:
    extra = [(k, f) for k, f in figures.items() if f'src="{html.escape(f)}"' not in body]
    if not extra:
        return ""
    return "<h2>More figures</h2>\n" + "\n".join(
        f'<figure><img src="{html.escape(f)}" alt="{html.escape(k)}" loading="lazy">'
        f"<figcaption>{html.escape(k)}</figcaption></figure>" for k, f in extra)


def write_html_report(out_dir: str | Path, summary: dict, figures: dict[str, str],
                      animations: dict[str, str], *, markdown: str | None = None,
                      embed_animations: bool = True) -> Path:
    """Write ``report.html`` into ``out_dir`` beside report.md.

    Args:
        out_dir: the folder that holds report.md, the figures and the animations.
        summary: the summary that metrics.json holds (its step titles label the animations).
        figures: {key: file name} of PNG figures in out_dir; those the Markdown does not show
            are added at the end.
        animations: {step key: file name} of HTML animations in out_dir.
        markdown: the report's Markdown; default: out_dir/report.md.
        embed_animations: also show each animation in an iframe (else links only).

    Returns:
        The path of report.html.
    """
    out = Path(out_dir)
    text = markdown if markdown is not None else (out / "report.md").read_text(encoding="utf-8")
    body = markdown_to_html(text)
    section = _animation_section(summary, animations, embed_animations)
    first_step = body.find("<h2>Step")
    if section and first_step >= 0:
        body = body[:first_step] + section + "\n" + body[first_step:]
    else:
        body += "\n" + section
    body += "\n" + _extra_figures(body, figures)
    title = html.escape(summary.get("paper", "Reproduction report"))
    page = f"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>Reproduction: {title}</title>
<style>{CSS}</style>
</head>
<body>
{body}
<p><small>Written by <code>taskspace_fsmc.viz.html_report</code> from report.md;
numbers in metrics.json.</small></p>
</body>
</html>
"""
    return atomic_write_text(out / "report.html", page)
