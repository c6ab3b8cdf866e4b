"""The report's Markdown is rendered by markdown-it-py and the pipeline file's comments read by tomlkit."""
from __future__ import annotations

from html.parser import HTMLParser

from idkit.reporting.report import _table, markdown_to_html, pipeline_comments, slug


class _Tags(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.tags: list[tuple[str, dict]] = []
        self.text: list[str] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))

    def handle_data(self, data):
        self.text.append(data)


def _parse(html: str) -> _Tags:
    p = _Tags()
    p.feed(html)
    return p


def test_markdown_headings_tables_and_escaping():
    text = "\n".join(["# 1. Identification", "", "A <script>alert(1)</script> and [bad](javascript:alert(1)).", "",
                      *_table(["output", "max |e|"], [["x", "a|b"], ["v", 2.5]]), "", "- one", "- two"])
    p = _parse(markdown_to_html(text, title="t"))
    heads = [a for t, a in p.tags if t == "h1"]
    assert heads == [{"id": slug("1. Identification")}] and slug("1. Identification") == "1-identification"
    assert "script" not in [t for t, _ in p.tags]  # raw HTML is text, not markup
    assert "<script>alert(1)</script>" in "".join(p.text)
    assert all("javascript" not in a.get("href", "") for t, a in p.tags if t == "a")
    assert [t for t, _ in p.tags].count("th") == 2 and [t for t, _ in p.tags].count("td") == 4
    assert "max |e|" in p.text and "a|b" in p.text  # the escaped pipes are cell text
    assert [t for t, _ in p.tags].count("li") == 2


def test_pipeline_comments_from_tomlkit(tmp_path):
    f = tmp_path / "p.toml"
    f.write_text('top = 1  # outside a table: not reported\n'
                 '[identify]\n'
                 'data = "log#1.csv"   # the \'#\' in the string is not a comment\n'
                 '# two lines\n# above\n\n'
                 'free = [\n  "a",  # inside the array\n  "b",\n]\n'
                 '[montecarlo.gains]\n'
                 'k1 = { lo = 1, hi = 2 }  # uniform\n'
                 'k2 = 3\n')
    c = pipeline_comments(f)
    assert c == {"identify.data": '`data = "log#1.csv"   # the \'#\' in the string is not a comment`',
                 "identify.free": 'two lines above (`free = [\n  "a",  # inside the array\n  "b",\n]`)',
                 "montecarlo.gains.k1": "`k1 = { lo = 1, hi = 2 }  # uniform`"}
    f.write_text("[a\nbroken")
    assert pipeline_comments(f) == {} and pipeline_comments(tmp_path / "missing.toml") == {}
