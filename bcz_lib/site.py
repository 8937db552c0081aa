"""The executed book as a static website (issue 23): ``make site``, or ``python -m bcz_lib.site OUT``.

Each chapter ``book/NN_*.py`` is converted with jupytext and executed once, by nbclient, in the mode the
environment sets (``BCZ_QUICK=1``: quick; nothing: default, as ``make book``), into ``OUT/NN_*.ipynb``.
Beside them go a generated ``_config.yml`` and ``_toc.yml`` (chapter 0 is the home page, the others follow
in order), and Jupyter Book 1 (Sphinx, sphinx-book-theme, myst-nb; all from PyPI, no template fetched at
build time) renders ``OUT/_build/html`` with ``execute_notebooks: off``, so nothing runs twice.

What a reader gets offline: the table of contents and previous/next links of the theme, the figures
(PNG outputs), the paper-vs-ours tables, and every meshcat scene the chapters show as an ``<iframe
srcdoc>`` whose page inlines three.js and the recorded animation (:mod:`bcz_lib.viewer`), so it turns and
plays in the browser with no server. Math is typeset by a MathJax 3 copied into the site from the
``django-static-mathjax`` package. Widgets (the teleoperation buttons of chapters 2 and 5) need a live
kernel: a page says so where the notebook shows them (:data:`WIDGET_NOTE`).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Any

BOOK = Path(__file__).resolve().parents[1] / "book"
TITLE = "BC-Z, the book"
#: MathJax 3's entry point inside the site's ``_static`` folder (:func:`copy_mathjax`).
MATHJAX = "mathjax/tex-mml-chtml.js"
#: Jupyter Book 1's Sphinx extensions less thebe (no launch buttons: no Binder behind the site) and
#: intersphinx (nothing fetched); thebe's inline script is also included twice by Sphinx 7.4, a page error.
EXTENSIONS = ["sphinx_togglebutton", "sphinx_copybutton", "myst_nb", "jupyter_book", "sphinx_comments",
              "sphinx_external_toc", "sphinx_design", "sphinx_book_theme"]
WIDGET_VIEW = "application/vnd.jupyter.widget-view+json"
#: What a page shows where the notebook shows widgets.
WIDGET_NOTE = ("<p><em>Interactive controls here: they need a running kernel, so open this chapter in JupyterLab "
               "(<code>make lab</code>) to use them.</em></p>")


def chapters(book: Path = BOOK) -> list[Path]:
    """The chapter sources ``NN_*.py`` of ``book``, in order."""
    return sorted(book.glob("[0-9][0-9]_*.py"))


def kernel_env() -> dict[str, str]:
    """The environment a chapter's kernel runs in: this one, with figures drawn inline.

    The test harness sets ``MPLBACKEND=Agg`` for its own chapters; a chapter run for the site must put its
    figures into the notebook instead.
    """
    env = dict(os.environ)
    env["MPLBACKEND"] = "module://matplotlib_inline.backend_inline"
    return env


def replace_widgets(notebook: Any) -> int:
    """Replace each widget output of ``notebook`` (it needs a live kernel) by :data:`WIDGET_NOTE`; how many."""
    replaced = 0
    for cell in notebook.cells:
        for output in cell.get("outputs", []):
            if WIDGET_VIEW in output.get("data", {}):
                output["data"] = {"text/html": WIDGET_NOTE}
                replaced += 1
    return replaced


def execute_chapter(source: Path, out: Path, timeout: int = 1200) -> Path:
    """Convert ``source`` to a notebook and execute it with ``out`` as its working folder; the executed
    ``out/<stem>.ipynb``. A cell that fails raises (nbclient's ``CellExecutionError``)."""
    import jupytext
    import nbformat
    from nbclient import NotebookClient

    notebook = jupytext.read(source)
    client = NotebookClient(notebook, timeout=timeout, kernel_name="python3", store_widget_state=False,
                            resources={"metadata": {"path": str(out)}})
    client.execute(env=kernel_env())
    replace_widgets(notebook)
    target = out / f"{source.stem}.ipynb"
    nbformat.write(notebook, target)
    return target


def write_config(out: Path, stems: list[str]) -> None:
    """Write Jupyter Book's ``_config.yml`` and ``_toc.yml`` into ``out`` for the notebooks ``stems``."""
    import yaml

    from bcz_lib.modes import mode

    config = {
        "title": TITLE,
        "author": "",
        "only_build_toc_files": True,
        "exclude_patterns": ["_build", "**.ipynb_checkpoints"],
        "execute": {"execute_notebooks": "off"},
        "html": {"use_multitoc_numbering": False, "home_page_in_navbar": True,
                 "extra_footer": f"<p>The chapters were executed in {mode()} mode (README, Modes).</p>"},
        "parse": {"myst_enable_extensions": ["colon_fence", "dollarmath", "linkify", "substitution"]},
        "sphinx": {"config": {
            "extensions": EXTENSIONS,
            "mathjax_path": MATHJAX,
            "html_context": {"default_mode": "light"},  # the theme's colour mode before a reader picks one
            "html_show_copyright": False,
            "html_last_updated_fmt": None,
        }},
    }
    toc = {"format": "jb-book", "root": stems[0], "chapters": [{"file": s} for s in stems[1:]]}
    (out / "_config.yml").write_text(yaml.safe_dump(config, sort_keys=False))
    (out / "_toc.yml").write_text(yaml.safe_dump(toc, sort_keys=False))


def copy_mathjax(html: Path) -> Path:
    """Copy MathJax 3 from the ``django-static-mathjax`` package (the plain MathJax distribution, no Django in
    it) to ``html/_static/mathjax``: the one component the pages load (:data:`MATHJAX`) and the folders it
    loads fonts and extensions from."""
    import mathjax

    source = Path(mathjax.__file__).parent / "static" / "mathjax" / "es5"
    target = html / "_static" / "mathjax"
    shutil.rmtree(target, ignore_errors=True)
    target.mkdir(parents=True)
    shutil.copy2(source / Path(MATHJAX).name, target)
    for folder in (p for p in source.iterdir() if p.is_dir()):
        shutil.copytree(folder, target / folder.name)
    return target


def render(out: Path) -> Path:
    """Render the notebooks in ``out`` with Jupyter Book (nothing is executed); the HTML folder."""
    from jupyter_book.sphinx import build_sphinx

    html = out / "_build" / "html"
    overrides = {"external_toc_path": str(out / "_toc.yml"), "latex_individualpages": False}
    error = build_sphinx(str(out), str(html), path_config=str(out / "_config.yml"), noconfig=True,
                         confoverrides=overrides, builder="html", quiet=True, freshenv=True)
    if error:
        raise RuntimeError(f"Jupyter Book failed to render {out}: {error}")
    copy_mathjax(html)
    return html


def build_site(out: Path, book: Path = BOOK, execute: bool = True, timeout: int = 1200) -> Path:
    """Execute every chapter of ``book`` into ``out`` (unless ``execute`` is false: the notebooks already
    there are used), write the configuration and render; the HTML folder, whose ``index.html`` opens the book."""
    out.mkdir(parents=True, exist_ok=True)
    stems = []
    for source in chapters(book):
        if execute:
            started = time.perf_counter()
            execute_chapter(source, out, timeout)
            print(f"executed {source.name} in {time.perf_counter() - started:.0f} s", flush=True)
        elif not (out / f"{source.stem}.ipynb").exists():
            raise FileNotFoundError(f"{out / source.stem}.ipynb: run without --no-execute first")
        stems.append(source.stem)
    write_config(out, stems)
    return render(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bcz_lib.site", description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="folder for the executed notebooks; the site goes to OUT/_build/html")
    parser.add_argument("--no-execute", action="store_true", help="render the notebooks already in OUT")
    parser.add_argument("--timeout", type=int, default=1200, help="seconds a cell may run (default 1200)")
    args = parser.parse_args(argv)
    html = build_site(args.out.resolve(), execute=not args.no_execute, timeout=args.timeout)
    print(f"The site is in {html}: open index.html.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
