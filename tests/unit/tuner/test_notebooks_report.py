"""``make report`` (python -m tuner.notebooks): each notebook executed and rendered as HTML,
its outputs in its own folder under the report folder; a notebook that writes beside itself
(inside the checkout) or fails is one line and exit 2. Tiny notebooks: a kernel start each."""

from __future__ import annotations

from pathlib import Path

import nbformat
from nbformat.v4 import new_code_cell, new_notebook

from tuner.notebooks import main


def _book(folder: Path, name: str, *sources: str) -> Path:
    folder.mkdir(exist_ok=True)
    path = folder / f"{name}.ipynb"
    nbformat.write(new_notebook(cells=[new_code_cell(s) for s in sources]), path)
    return path


def test_every_notebook_becomes_html_and_writes_only_into_its_folder(tmp_path, capsys):
    books = tmp_path / "notebooks"
    _book(books, "a", "import os\nfrom pathlib import Path\n"
                      "out = Path(os.environ['TUNER_NOTEBOOK_OUTPUT'])\n"
                      "(out / 'table.csv').write_text('x\\n1\\n')\nprint('hello from a')")
    _book(books, "b", "print(6 * 7)")
    reports = tmp_path / "reports"
    assert main(["--out", str(reports), "--notebooks", str(books)]) == 0
    assert "hello from a" in (reports / "a.html").read_text()
    assert "42" in (reports / "b.html").read_text()
    assert (reports / "a_files" / "table.csv").is_file()
    assert sorted(p.name for p in books.iterdir()) == ["a.ipynb", "b.ipynb"]
    assert "2 reports in" in capsys.readouterr().out


def test_a_notebook_writing_beside_itself_is_refused(tmp_path, capsys):
    books = tmp_path / "notebooks"
    _book(books, "stray", "open('left_behind.txt', 'w').write('x')")
    assert main(["--out", str(tmp_path / "reports"), "--notebooks", str(books)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "wrote inside the checkout: left_behind.txt" in err
    assert not (tmp_path / "reports" / "stray.html").exists()


def test_a_failing_cell_is_one_line(tmp_path, capsys):
    books = tmp_path / "notebooks"
    _book(books, "bad", "raise ValueError('no such run')")
    assert main(["--out", str(tmp_path / "reports"), "--notebooks", str(books)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "bad.ipynb: a cell failed" in err and "no such run" in err
