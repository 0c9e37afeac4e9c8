"""The documentation site's hook (docs/_hooks/sgcmg_docs.py): the generated command-line page and
the check that the built notebook pages carry their figures.

References: the command line's own ``--help`` output (argparse printing it, as a user sees it), PNG
bytes made here, and notebooks written here with a known number of figures.  The site itself is
built by ``mkdocs build --strict`` in .ci/run, not here (mkdocs is not in the test environment).
"""

from __future__ import annotations

import base64
import contextlib
import importlib.util
import io
import json
import pathlib
import re

import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
PNG = b"\x89PNG\r\n\x1a\n" + b"\x00" * 24


def _hook():
    spec = importlib.util.spec_from_file_location("sgcmg_docs", REPO / "docs" / "_hooks" / "sgcmg_docs.py")
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


hook = _hook()


def _printed_help(argv, monkeypatch) -> str:
    """What ``sgcmg ARGV --help`` prints, through the command line's own parser."""
    from sgcmg_cli.main import build_parser

    monkeypatch.setenv("COLUMNS", str(hook.HELP_COLUMNS))
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as exc:
        build_parser().parse_args([*argv, "--help"])
    assert exc.value.code == 0
    return out.getvalue().rstrip()


def test_cli_page_holds_every_commands_help_as_the_command_prints_it(monkeypatch):
    page = hook.cli_help_markdown()
    sections = page.split("\n## ")
    titles = [s.split("\n", 1)[0].strip().strip("#").strip() for s in sections]
    from sgcmg_cli.main import build_parser

    commands = [n for n, _ in hook.subcommands(build_parser())]
    # every command the parser knows, none twice, with the top-level help first
    assert titles == ["`sgcmg`"] + [f"`sgcmg {n}`" for n in commands]
    assert {"fit", "sweep", "simulate", "campbell", "import"} <= set(commands)
    for argv, section in zip([[]] + [[n] for n in commands], sections):
        block = section.split("```text\n", 1)[1].rsplit("\n```", 1)[0]
        assert block == _printed_help(argv, monkeypatch)


def _notebook(path: pathlib.Path, n_png: int) -> None:
    png = base64.b64encode(PNG).decode()
    outputs = [{"output_type": "display_data", "data": {"image/png": png}, "metadata": {}}] * n_png
    outputs.append({"output_type": "stream", "name": "stdout", "text": "saved"})
    cells = [{"cell_type": "code", "source": "", "metadata": {}, "outputs": outputs, "execution_count": 1}]
    path.write_text(json.dumps({"cells": cells, "metadata": {}, "nbformat": 4, "nbformat_minor": 5}))


def _page(site: pathlib.Path, stem: str, n_png: int, extra: str = "") -> None:
    png = base64.b64encode(PNG).decode()
    imgs = "".join(
        f'<div><img alt="No description has been provided" src="data:image/png;base64,{png}"/></div>'
        for _ in range(n_png)
    )
    page = site / "notebooks" / stem / "index.html"
    page.parent.mkdir(parents=True)
    page.write_text(f"<html><body>{imgs}{extra}</body></html>")


def test_embedded_pngs_counts_only_inline_png_images():
    png = base64.b64encode(PNG).decode()
    jpeg = base64.b64encode(b"\xff\xd8\xff\xe0" + b"\x00" * 20).decode()
    html = (
        f'<img src="data:image/png;base64,{png}">'  # counted
        f'<img class="x" src="data:image/png;base64,{png[:20]}\n{png[20:]}" alt="">'  # wrapped base64: counted
        f'<img src="data:image/png;base64,{jpeg}">'  # says png, is not
        '<img src="figures/fig.png">'  # a file, not embedded
        f"<p>data:image/png;base64,{png}</p>"  # not an image
    )
    assert hook.embedded_pngs(html) == 2


def test_notebook_page_check_finds_missing_figures(tmp_path):
    executed, site = tmp_path / "executed", tmp_path / "site"
    executed.mkdir()
    _notebook(executed / "01_a.ipynb", 3)
    _notebook(executed / "02_b.ipynb", 2)
    _page(site, "01_a", 3)
    _page(site, "02_b", 1)  # one figure lost in rendering
    problems = hook.check_notebook_pages(site, executed, {"01_a.ipynb": 3, "02_b.ipynb": 2})
    assert len(problems) == 1 and "02_b" in problems[0] and "1 embedded PNGs" in problems[0]
    # the executed notebook itself short of the figures the notebook test expects
    problems = hook.check_notebook_pages(site, executed, {"01_a.ipynb": 4, "02_b.ipynb": 1})
    assert len(problems) == 2 and any("expected >= 4" in p for p in problems)
    # a notebook page that was not built
    _notebook(executed / "03_c.ipynb", 1)
    assert any("no page" in p for p in hook.check_notebook_pages(site, executed, {}))
    assert hook.check_notebook_pages(site, tmp_path / "empty", {})[0].startswith("no executed notebook")


def test_expected_figures_are_those_the_notebook_test_expects():
    nbtest = pytest.importorskip("test_notebooks")
    assert hook.expected_figures() == {k: len(v) for k, v in nbtest.EXPECTED_FIGURES.items()}


def test_notebook_pages_render_the_executed_copy_where_there_is_one(tmp_path):
    (tmp_path / "notebooks").mkdir()
    for name in ("01_a.ipynb", "02_b.ipynb"):
        _notebook(tmp_path / "notebooks" / name, 0)
    executed = tmp_path / "executed"
    executed.mkdir()
    _notebook(executed / "02_b.ipynb", 1)
    got = hook.notebook_sources(tmp_path, str(executed))
    assert got == {
        "notebooks/01_a.ipynb": tmp_path / "notebooks" / "01_a.ipynb",
        "notebooks/02_b.ipynb": executed / "02_b.ipynb",
    }
    assert hook.notebook_sources(tmp_path, "")["notebooks/02_b.ipynb"] == tmp_path / "notebooks" / "02_b.ipynb"


# ------------------------------------------------------------------------- the public-name check
# The same function the docs build's hook calls (on_pre_build), here in the test environment (griffe
# is pinned in the test extra): a public name without a docstring fails the tests, not only the site.
@pytest.mark.parametrize("package", hook.PACKAGES)
def test_every_public_name_has_a_docstring(package):
    assert hook.undocumented(package) == []


def test_public_name_check_finds_what_lacks_a_docstring(tmp_path):
    pkg = tmp_path / "pkgdoc"
    pkg.mkdir()
    (pkg / "_impl.py").write_text(
        'A = 1\n\nB = 2\n"""B\'s docstring."""\n\n\ndef f():\n    """f\'s docstring."""\n\n\ndef g():\n    pass\n'
    )
    # an annotated __all__, as the project's packages write it, and re-exports through an alias
    (pkg / "__init__.py").write_text(
        '"""A package."""\n\nfrom ._impl import A, B, f, g\n\n__all__: list[str] = ["A", "B", "f", "g", "missing"]\n'
    )
    got = hook.undocumented("pkgdoc", tmp_path)
    assert got == ["pkgdoc.A", "pkgdoc.g", "pkgdoc.missing (in __all__ but not defined)"]


def test_public_name_check_refuses_a_package_without_all(tmp_path):
    # a package whose __all__ griffe cannot see would otherwise pass the check on nothing
    pkg = tmp_path / "noall"
    pkg.mkdir()
    (pkg / "__init__.py").write_text('"""A package."""\n\nX = 1\n')
    with pytest.raises(RuntimeError, match="no __all__"):
        hook.undocumented("noall", tmp_path)


def test_docs_and_tests_pin_the_same_griffe_and_the_build_is_not_quiet():
    import tomllib

    extras = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["optional-dependencies"]
    pins = {e: [d for d in extras[e] if d.split("==")[0].strip() == "griffelib"] for e in ("docs", "test")}
    assert pins["docs"] == pins["test"] and len(pins["docs"]) == 1 and "==" in pins["docs"][0]
    # `mkdocs build -q` drops warnings before --strict counts them (mkdocs 1.6): the CI build is not quiet
    build = [line for line in (REPO / ".ci" / "run").read_text().splitlines() if "mkdocs build" in line]
    assert build and all("--strict" in line and " -q" not in line for line in build)


# ----------------------------------------------------------------------------- the site offline
# The site must read the same without a network (issue 32): MathJax and every style, font and image
# come from the site itself.  The reference is hand-written HTML and CSS with known external loads.
def _write(path: pathlib.Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)


def test_external_resources_finds_every_load_from_outside_and_no_link(tmp_path):
    site = tmp_path / "site"
    _write(
        site / "index.html",
        "<html><head>"
        '<script src="https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js"></script>'  # 1
        '<link rel="stylesheet" href="https://fonts.googleapis.com/css?family=Roboto">'  # 2
        '<link rel="preconnect" href="https://fonts.gstatic.com" crossorigin>'  # 3
        '<link rel="next" href="https://example.org/next/">'  # a relation, loads nothing
        "<style>@import url('//cdn.example.org/x.css'); p { color: red }</style>"  # 4
        '<script src="assets/javascripts/bundle.js"></script><script src=""> </script>'
        "</head><body>"
        '<a href="https://squidfunk.github.io/mkdocs-material/">a link, loads nothing</a>'
        '<img src="//img.example.org/a.png"><img srcset="b.png 1x, https://img.example.org/b2.png 2x">'  # 5, 6
        '<svg xmlns="http://www.w3.org/2000/svg"><use href="#icon"/></svg>'  # a namespace, not a URL
        '<div style="background: url(&quot;https://img.example.org/bg.png&quot;)"></div>'  # 7
        '<img src="data:image/png;base64,AAAA"><iframe src="HTTPS://frame.example.org/"></iframe>'  # 8
        "<p>https://example.org in text</p></body></html>",
    )
    _write(site / "sub" / "page" / "index.html", '<html><head><script src="../../x.js"></script></head></html>')
    _write(
        site / "assets" / "style.css",
        '@font-face { src: url("https://fonts.gstatic.com/r.woff2") format("woff2"), url(fonts/local.woff) }'  # 9
        '\n@import "http://cdn.example.org/y.css";\n.a { background: url(data:image/svg+xml;utf8,<svg/>) }',  # 10
    )
    _write(site / "assets" / "code.js", 'var cdn = "https://cdn.jsdelivr.net/npm/speech-rule-engine@";')  # not read
    found = hook.external_resources(site)
    assert found == [
        "assets/style.css: https://fonts.gstatic.com/r.woff2",
        "assets/style.css: http://cdn.example.org/y.css",
        "index.html: https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js",
        "index.html: https://fonts.googleapis.com/css?family=Roboto",
        "index.html: https://fonts.gstatic.com",
        "index.html: //cdn.example.org/x.css",
        "index.html: //img.example.org/a.png",
        "index.html: https://img.example.org/b2.png",
        "index.html: https://img.example.org/bg.png",
        "index.html: HTTPS://frame.example.org/",
    ]
    # the command-line form that .ci/run calls: non-zero with the list, zero on a site without any
    assert hook.main(["offline", str(site)]) == 1
    clean = tmp_path / "clean"
    _write(clean / "index.html", '<html><head><script src="assets/mathjax/tex-mml-chtml.js"></script></head></html>')
    assert hook.external_resources(clean) == [] and hook.main(["offline", str(clean)]) == 0
    assert hook.main(["offline", str(tmp_path / "nothing")]) == 1


def _config_lines(key: str) -> list[str]:
    """The lines of mkdocs.yml's top-level block ``key:`` (its items), comments dropped."""
    lines = (REPO / "mkdocs.yml").read_text().splitlines()
    start = lines.index(f"{key}:")
    block = []
    for line in lines[start + 1 :]:
        if line and not line.startswith((" ", "#")):
            break
        if line.strip() and not line.strip().startswith("#"):
            block.append(line.split(" #")[0].strip())
    return block


def test_site_config_loads_math_and_fonts_from_the_site():
    js = _config_lines("extra_javascript")
    assert js == ["- javascripts/mathjax.js", f"- {hook.MATHJAX_SCRIPT}"]
    # material's default font is Roboto from the Google Fonts CDN: the system's fonts instead
    assert "font: false" in _config_lines("theme")
    # no http(s) URL anywhere in mkdocs.yml outside comments (an extra_css, a logo, a font, an ENV default)
    text = [line.split("#")[0] for line in (REPO / "mkdocs.yml").read_text().splitlines()]
    assert not [line for line in text if "http://" in line or "https://" in line or "//cdn" in line]


def test_docs_extra_pins_the_mathjax_the_hook_serves():
    import tomllib

    docs = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["optional-dependencies"]["docs"]
    pins = [d for d in docs if d.split("==")[0].strip() == hook.MATHJAX_DIST]
    assert len(pins) == 1 and pins[0].split("==")[1].startswith(hook.MATHJAX_MAJOR + ".")
    # and .ci/run checks the built site with the same function as the test below
    assert "sgcmg_docs.py offline site" in (REPO / ".ci" / "run").read_text()


def test_mathjax_copy_holds_what_the_pages_load():
    import importlib.metadata

    try:
        installed = importlib.metadata.version(hook.MATHJAX_DIST)
    except importlib.metadata.PackageNotFoundError:
        pytest.skip(f"{hook.MATHJAX_DIST} is in the docs extra, not the test extra (.ci/run builds the site)")
    root, files, version = hook.mathjax_files()
    assert version == ".".join(installed.split(".")[:3])  # the package's version is MathJax's, plus a build digit
    assert "tex-mml-chtml.js" in files and len(files) == len(set(files))
    # the CommonHTML fonts the script asks for by name, next to it
    script = (root / "tex-mml-chtml.js").read_text(encoding="utf-8")
    fonts = {f.rsplit("/", 1)[1] for f in files if f.startswith("output/chtml/fonts/woff-v2/")}
    named = set(re.findall(r"MathJax_[A-Za-z0-9-]+\.woff", script))
    assert named and named <= fonts
    assert {"input/tex/extensions/physics.js", "a11y/explorer.js", "sre/mathmaps/en.json"} <= set(files)
    assert "Apache License" in (root.parent / "LICENSE").read_text()


def test_mathjax_missing_is_a_clear_error(monkeypatch):
    import importlib.metadata

    def missing(name):
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(importlib.metadata, "distribution", missing)
    with pytest.raises(RuntimeError, match=r"MathJax is not installed.*pip install '\.\[docs\]'"):
        hook.mathjax_files()


def test_built_site_loads_nothing_from_outside(tmp_path):
    # the real site, where mkdocs is installed (the docs extra); in CI the docs step of .ci/run makes
    # the same check on the site it builds (`sgcmg_docs.py offline site`)
    pytest.importorskip("mkdocs")
    import os
    import subprocess
    import sys

    site = tmp_path / "site"
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1", "PYTHONPATH": str(REPO)}
    env.pop("SGCMG_EXECUTED_NOTEBOOKS", None)  # the stored notebooks: enough for what the pages load
    run = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(site)],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
    )
    assert run.returncode == 0, run.stderr[-3000:]
    assert hook.external_resources(site) == []
    physics = (site / "physics" / "index.html").read_text()
    assert 'class="arithmatex"' in physics and f'src="../{hook.MATHJAX_SCRIPT}"' in physics
    _, files, _ = hook.mathjax_files()
    assert all((site / hook.MATHJAX_SITE / f).is_file() for f in files)
    assert (site / hook.MATHJAX_SITE / "LICENSE").is_file()


def test_build_refuses_a_script_or_style_from_outside_the_site():
    exceptions = pytest.importorskip("mkdocs.exceptions")
    ok = {"extra_javascript": ["javascripts/mathjax.js", hook.MATHJAX_SCRIPT], "extra_css": []}
    assert hook.on_config(ok) is ok
    for key, url in [
        ("extra_javascript", "https://cdn.jsdelivr.net/npm/mathjax@3/es5/tex-mml-chtml.js"),
        ("extra_css", "//fonts.example.org/a.css"),
    ]:
        bad = {**ok, key: [*ok[key], url]}
        with pytest.raises(exceptions.PluginError, match="from outside the site"):
            hook.on_config(bad)
    with pytest.raises(exceptions.PluginError, match="lacks assets/mathjax/tex-mml-chtml.js"):
        hook.on_config({**ok, "extra_javascript": ["javascripts/mathjax.js"]})
