"""The report builder: self-contained HTML (figures embedded, text escaped) and Markdown links."""

from __future__ import annotations

import base64

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from knitcap.report import Report


def test_report_html_embeds_figures_and_markdown_links_them(tmp_path):
    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    png = tmp_path / "fig.png"
    fig.savefig(png)
    plt.close(fig)
    rep = Report("Demo <report>", intro="a & b")
    sec = rep.section("Head")
    sec.paragraphs.append("RMSD < 3 mm")
    sec.tables.append((["a", "b"], [[1.23456, None]]))
    sec.figures.append((png, "the fitted head"))
    rep.number("RMSD", 2.5, "mm", command="knitcap fit-head c.ply --out h.json", paper="2.61")
    html_path, md_path = rep.write(tmp_path)
    text = html_path.read_text()
    assert base64.b64encode(png.read_bytes()).decode()[:200] in text
    assert "Demo &lt;report&gt;" in text and "a &amp; b" in text and "RMSD &lt; 3 mm" in text
    assert "src='http" not in text and 'src="http' not in text  # nothing fetched from outside
    md = md_path.read_text()
    assert "![the fitted head](fig.png)" in md
    assert "| RMSD | 2.5 | mm | 2.61 | `knitcap fit-head c.ply --out h.json` |" in md
    assert "| 1.235 | – |" in md


def test_atomic_writes_get_the_ordinary_file_mode(tmp_path):
    from knitcap.fileio import write_json_atomic

    path = tmp_path / "x.json"
    write_json_atomic({"a": 1}, path)
    assert path.stat().st_mode & 0o777 == 0o644
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".x.json")]  # no temporary left
