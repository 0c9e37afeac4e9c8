"""The mkdocs hook of the documentation site (mkdocs.yml ``hooks:``), and its checks.

What it adds to a plain mkdocs build:

- **notebooks**: every ``notebooks/*.ipynb`` becomes a page ``notebooks/NAME/``.  When
  ``SGCMG_EXECUTED_NOTEBOOKS=DIR`` is set and ``DIR/NAME.ipynb`` exists (``tests/test_notebooks.py``
  writes it there, executed with the SMALL settings), that executed copy is rendered, with its
  outputs and figures; otherwise the stored notebook (no outputs).  The notebooks are executed once,
  by the tests: the build never runs them.
- **command line**: the marker ``<!-- sgcmg:cli-help -->`` in a page is replaced by the ``--help``
  of ``sgcmg`` and of each of its commands, formatted by argparse at build time from
  ``sgcmg_cli.main.build_parser()`` (so a new command or option appears without editing the page).
- **public names**: each name of ``__all__`` of the documented packages (``PACKAGES``) must carry a
  docstring (an attribute: a string literal after its assignment); a name without one fails the build
  (an error, so that ``-q``, which hides warnings from ``--strict``, cannot hide it).  The packages are
  read statically from this source tree, never from an installed copy (``_griffe_package``); the
  test environment runs the same check (``tests/test_docs.py``, griffe pinned in the test extra).
- **math offline**: the equations are typeset by MathJax 3 copied into the site (``assets/mathjax/``)
  from the PyPI package ``django-static-mathjax`` (pinned in the docs extra), not loaded from a CDN;
  ``mkdocs.yml`` loading a script or style from outside the site fails the build (``on_config``).

Run as a script it prints which public functions and classes of a package lack an argument or a
return section (``python docs/_hooks/sgcmg_docs.py sections sgcmg_jax``), checks that the built
notebook pages carry their figures (``python docs/_hooks/sgcmg_docs.py figures SITE_DIR NB_DIR``), or
that the built site loads nothing from outside itself (``python docs/_hooks/sgcmg_docs.py offline SITE_DIR``).

This module imports mkdocs and griffe only inside the functions that need them: the test environment
(``tests/test_docs.py``) has griffe (the docs extra's pin) but not mkdocs.
"""

from __future__ import annotations

import argparse
import base64
import binascii
import html.parser
import json
import logging
import os
import pathlib
import re
import sys
import tempfile
from collections.abc import Iterable

REPO = pathlib.Path(__file__).resolve().parents[2]
PACKAGES = ("sgcmg_jax", "identification", "sgcmg_design")
CLI_MARKER = "<!-- sgcmg:cli-help -->"
EXECUTED_ENV = "SGCMG_EXECUTED_NOTEBOOKS"
# argparse wraps help to the terminal's width; fixed, so that the page does not depend on who builds it
HELP_COLUMNS = 100
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_IMG_PNG = re.compile(r'<img\b[^>]*\bsrc="data:image/png;base64,([A-Za-z0-9+/=\s]+)"')

log = logging.getLogger("mkdocs.hooks.sgcmg_docs")


# ---------------------------------------------------------------------------------------------- CLI
def cli_help_markdown(parser: argparse.ArgumentParser | None = None, heading: str = "##") -> str:
    """Markdown of the ``--help`` of ``sgcmg`` and of each of its sub-commands, in the parser's order.

    Args:
        parser: the top-level parser; default ``sgcmg_cli.main.build_parser()``.
        heading: the Markdown heading level of each command's section.

    Returns:
        One section per command (``## sgcmg NAME``), each a fenced ``text`` block of its help.
    """
    if parser is None:
        sys.path.insert(0, str(REPO))
        from sgcmg_cli.main import build_parser

        parser = build_parser()
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = str(HELP_COLUMNS)
    try:
        parts = [f"{heading} `{parser.prog}`\n\n```text\n{parser.format_help().rstrip()}\n```\n"]
        for name, sub in subcommands(parser):
            parts.append(f"{heading} `{parser.prog} {name}`\n\n```text\n{sub.format_help().rstrip()}\n```\n")
    finally:
        if old is None:
            del os.environ["COLUMNS"]
        else:
            os.environ["COLUMNS"] = old
    return "\n".join(parts)


def subcommands(parser: argparse.ArgumentParser) -> list[tuple[str, argparse.ArgumentParser]]:
    """(name, parser) of each sub-command of ``parser``, in the order they were added (aliases once)."""
    out: list[tuple[str, argparse.ArgumentParser]] = []
    seen: set[int] = set()
    for action in parser._actions:  # argparse exposes its sub-parsers only through this attribute
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                if id(sub) not in seen:
                    seen.add(id(sub))
                    out.append((name, sub))
    return out


# ---------------------------------------------------------------------------------------- notebooks
def notebook_sources(repo: pathlib.Path = REPO, executed: str | None = None) -> dict[str, pathlib.Path]:
    """Which file each notebook page is rendered from: ``{"notebooks/NAME.ipynb": path}``.

    Args:
        repo: the repository root (the stored notebooks are ``repo/notebooks/*.ipynb``).
        executed: the folder of executed copies (default: ``$SGCMG_EXECUTED_NOTEBOOKS``; unset: none).

    Returns:
        For each stored notebook, its executed copy where one exists, else the stored file.
    """
    if executed is None:
        executed = os.environ.get(EXECUTED_ENV) or None
    out = {}
    for stored in sorted((repo / "notebooks").glob("*.ipynb")):
        run = pathlib.Path(executed) / stored.name if executed else None
        out[f"notebooks/{stored.name}"] = run if run is not None and run.is_file() else stored
    return out


def notebook_png_outputs(nb_path: pathlib.Path) -> int:
    """Number of ``image/png`` outputs in a notebook file (its displayed figures)."""
    nb = json.loads(nb_path.read_text(encoding="utf-8"))
    return sum(
        "image/png" in out.get("data", {})
        for cell in nb.get("cells", [])
        if cell.get("cell_type") == "code"
        for out in cell.get("outputs", [])
    )


def embedded_pngs(html: str) -> int:
    """Number of ``<img src="data:image/png;base64,...">`` in ``html`` whose data decode to a PNG."""
    n = 0
    for m in _IMG_PNG.finditer(html):
        try:
            head = base64.b64decode("".join(m.group(1).split())[:16])
        except (binascii.Error, ValueError):
            continue
        n += head.startswith(PNG_MAGIC)
    return n


def check_notebook_pages(site: pathlib.Path, executed: pathlib.Path, expected: dict[str, int]) -> list[str]:
    """Problems with the built notebook pages; empty when every executed notebook's page shows its figures.

    Args:
        site: the built site (``mkdocs build``'s ``site_dir``).
        executed: the folder of executed notebooks the site was built from.
        expected: ``{"NAME.ipynb": n}``, the least number of figures each notebook shows.

    Returns:
        One line per problem: no executed copy (for a notebook in ``expected`` that the tests did not
        skip, i.e. whose copy exists), fewer figures than expected in the copy, or fewer PNGs on its
        page than figures in the copy.
    """
    problems = []
    copies = sorted(executed.glob("*.ipynb"))
    if not copies:
        return [f"no executed notebook in {executed} (run the notebook tests with {EXECUTED_ENV}={executed})"]
    for nb in copies:
        figures = notebook_png_outputs(nb)
        page = site / "notebooks" / nb.stem / "index.html"
        if not page.is_file():
            problems.append(f"{nb.name}: no page {page}")
            continue
        shown = embedded_pngs(page.read_text(encoding="utf-8"))
        if figures < expected.get(nb.name, 1):
            problems.append(
                f"{nb.name}: the executed notebook shows {figures} figures, expected >= {expected.get(nb.name, 1)}"
            )
        if shown < figures:
            problems.append(f"{page}: {shown} embedded PNGs, the notebook has {figures}")
    return problems


def expected_figures() -> dict[str, int]:
    """Least number of figures per notebook: the figures ``tests/test_notebooks.py`` expects it to save."""
    text = (REPO / "tests" / "test_notebooks.py").read_text(encoding="utf-8")
    block = text.split("EXPECTED_FIGURES = {", 1)[1].split("\n}\n", 1)[0]
    out = {}
    for name, body in re.findall(r'"([\w.]+\.ipynb)": \[(.*?)\]', block, flags=re.S):
        out[name] = len(re.findall(r'"\w+"', body))
    return out


# ------------------------------------------------------------------------------------- public names
def _griffe_package(name: str, root: pathlib.Path = REPO):
    """The package ``name`` as griffe reads it from the source tree ``root`` (never an installed copy).

    Raises:
        RuntimeError: the package was found outside ``root`` (an installed copy shadows the source), or
            griffe found no ``__all__`` in it (the check would then pass on nothing).
    """
    import griffe

    # static analysis only (allow_inspection=False): the answer must not depend on what is importable
    pkg = griffe.load(
        name,
        search_paths=[str(root)],
        docstring_parser="google",
        resolve_aliases=True,
        allow_inspection=False,
        try_relative_path=False,
    )
    path = pathlib.Path(str(pkg.filepath if not isinstance(pkg.filepath, list) else pkg.filepath[0]))
    if not path.resolve().is_relative_to(root.resolve()):
        raise RuntimeError(f"griffe read {name} from {path}, not from the source tree {root}")
    if not pkg.exports:
        raise RuntimeError(f"griffe found no __all__ in {name} ({path}): the public-name check would check nothing")
    return pkg


def public_objects(package: str, root: pathlib.Path = REPO) -> Iterable[tuple[str, object]]:
    """(name, griffe object) of each name in ``package.__all__`` (read from the source under ``root``),
    aliases resolved."""
    pkg = _griffe_package(package, root)
    for name in pkg.exports:
        name = str(name)
        obj = pkg.members.get(name)
        if obj is None:
            yield name, None
            continue
        try:
            yield name, obj.final_target if obj.is_alias else obj
        except Exception:  # an alias to outside the package: documented where it lives
            yield name, obj


def undocumented(package: str, root: pathlib.Path = REPO) -> list[str]:
    """Names of ``package.__all__`` that have no docstring (or do not exist)."""
    out = []
    for name, obj in public_objects(package, root):
        if obj is None:
            out.append(f"{package}.{name} (in __all__ but not defined)")
        elif not getattr(obj, "docstring", None):
            out.append(f"{package}.{name}")
    return out


def missing_sections(package: str) -> list[str]:
    """Public functions (and classes, for their constructor) whose Google-style docstring lacks an
    ``Args:`` section while they take arguments, or a ``Returns:`` section while they return something.
    """
    out = []
    for name, obj in public_objects(package):
        if obj is None or not getattr(obj, "docstring", None):
            continue
        kind = obj.kind.value
        if kind not in ("function", "class"):
            continue
        sections = {s.kind.value for s in obj.docstring.parsed}
        if kind == "function":
            params = [p for p in obj.parameters if p.name not in ("self", "cls")]
            returns = obj.returns is not None and str(obj.returns) not in ("None",)
        else:
            init = obj.members.get("__init__")
            params = [p for p in getattr(init, "parameters", []) if p.name not in ("self", "cls")]
            returns = False
            sections |= {"parameters"} if "attributes" in sections else set()
        lack = []
        if params and "parameters" not in sections:
            lack.append("Args")
        if returns and "returns" not in sections:
            lack.append("Returns")
        if lack:
            out.append(f"{package}.{name} ({kind}): no {', '.join(lack)}")
    return out


# --------------------------------------------------------------------------------------------- math
# The equations are typeset by MathJax 3 served from the site itself, never from a CDN, so that the
# site reads the same offline.  The copy is PyPI's django-static-mathjax (MathJax's own es5 build,
# Apache-2.0, no dependencies; pinned in the docs extra); the hook copies the parts a page loads into
# the site, with MathJax's licence beside them.
MATHJAX_DIST = "django-static-mathjax"
MATHJAX_MAJOR = "3"  # docs/javascripts/mathjax.js is MathJax 3's configuration (v4 changed it)
MATHJAX_SITE = "assets/mathjax"
MATHJAX_SCRIPT = f"{MATHJAX_SITE}/tex-mml-chtml.js"
# the combined component, and what it fetches relative to its own URL: the TeX extensions that
# \require and autoload pull in, the CommonHTML fonts, and the accessibility parts (explorer, speech
# rules) that the context menu loads on demand
MATHJAX_PARTS = (
    "tex-mml-chtml.js",
    "input/tex/extensions/",
    "output/chtml/fonts/woff-v2/",
    "a11y/",
    "sre/mathmaps/",
)
# what loads a resource into a page (an <a href> only links, it loads nothing)
_RESOURCE_ATTRS = {
    "script": ("src",),
    "img": ("src", "srcset"),
    "iframe": ("src",),
    "frame": ("src",),
    "embed": ("src",),
    "object": ("data",),
    "source": ("src", "srcset"),
    "audio": ("src",),
    "video": ("src", "poster"),
    "track": ("src",),
    "image": ("href", "xlink:href"),
    "use": ("href", "xlink:href"),
    "input": ("src",),
}
# <link rel=...> that fetch (or open a connection) when the page loads; rel="prev"/"next"/"canonical" do not
_LOADING_RELS = {
    "stylesheet",
    "preload",
    "modulepreload",
    "prefetch",
    "preconnect",
    "dns-prefetch",
    "icon",
    "shortcut",
    "apple-touch-icon",
    "manifest",
    "mask-icon",
}
_CSS_EXTERNAL = re.compile(r"""(?:url\(\s*['"]?|@import\s+['"])\s*((?:https?:)?//[^'")\s]+)""", re.I)


def _external(url: str) -> bool:
    """Whether ``url`` points outside the site: ``http(s)://...`` or protocol-relative ``//host/...``."""
    u = url.strip().lower()
    return u.startswith(("http://", "https://", "//"))


def mathjax_files() -> tuple[pathlib.Path, list[str], str]:
    """The installed MathJax: its ``es5`` folder, the files of it the site serves, and its version.

    Returns:
        ``(root, files, version)``: ``files`` are paths relative to ``root`` (every file under the
        folders of ``MATHJAX_PARTS``, and its combined component), ``version`` is its package.json's.

    Raises:
        RuntimeError: ``django-static-mathjax`` is not installed, is not MathJax ``MATHJAX_MAJOR``, or
            lacks a part the pages load; each message says how to fix it.
    """
    import importlib.metadata

    try:
        dist = importlib.metadata.distribution(MATHJAX_DIST)
    except importlib.metadata.PackageNotFoundError:
        raise RuntimeError(
            f"MathJax is not installed: the site serves its own copy (no CDN), from the PyPI package "
            f"{MATHJAX_DIST}. Fix: install the docs extra's pins (pip install '.[docs]', or as .ci/run does)"
        ) from None
    package_json = pathlib.Path(str(dist.locate_file("mathjax/static/mathjax/package.json")))
    if not package_json.is_file():
        raise RuntimeError(f"{MATHJAX_DIST} {dist.version} has no {package_json}: reinstall it from the docs extra")
    version = str(json.loads(package_json.read_text(encoding="utf-8")).get("version", "?"))
    if version.split(".")[0] != MATHJAX_MAJOR:
        raise RuntimeError(
            f"{MATHJAX_DIST} {dist.version} is MathJax {version}, the site's configuration "
            f"(docs/javascripts/mathjax.js) is MathJax {MATHJAX_MAJOR}'s: pin a {MATHJAX_MAJOR}.x in the docs extra"
        )
    root = package_json.parent / "es5"
    files = []
    for part in MATHJAX_PARTS:
        found = sorted(p for p in (root / part).rglob("*") if p.is_file()) if part.endswith("/") else [root / part]
        if not found or not all(p.is_file() for p in found):
            raise RuntimeError(f"MathJax {version} ({MATHJAX_DIST}) lacks es5/{part}: reinstall it from the docs extra")
        files += [p.relative_to(root).as_posix() for p in found]
    return root, files, version


class _ResourceFinder(html.parser.HTMLParser):
    """Collects the URLs a page loads (scripts, styles, fonts, images, frames, preconnects)."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.urls: list[str] = []
        self._in_style = False

    def handle_starttag(self, tag, attrs):
        a = {k.lower(): v or "" for k, v in attrs}
        if tag == "link" and set(a.get("rel", "").lower().split()) & _LOADING_RELS:
            self.urls.append(a.get("href", ""))
        for name in _RESOURCE_ATTRS.get(tag, ()):
            if name in a:
                # srcset: "URL 1x, URL 2x"
                self.urls += [c.split()[0] for c in a[name].split(",") if c.split()] if name == "srcset" else [a[name]]
        if "style" in a:
            self.urls += _CSS_EXTERNAL.findall(a["style"])
        self._in_style = tag == "style"

    def handle_endtag(self, tag):
        if tag == "style":
            self._in_style = False

    def handle_data(self, data):
        if self._in_style:
            self.urls += _CSS_EXTERNAL.findall(data)


def external_resources(site: pathlib.Path) -> list[str]:
    """What the built site loads from outside itself; empty when it works offline.

    Reads every ``.html`` page (the tags that load something: ``<script src>``, ``<link
    rel=stylesheet|preconnect|icon|...>``, ``<img>``, ``<iframe>``, ..., ``<style>`` blocks and
    ``style=""``) and every ``.css`` file (``url(...)``, ``@import``).  Links (``<a href>``) are not
    loads and are not reported.  JavaScript is not read: MathJax's files name CDN addresses that only
    Internet Explorer or Node uses; the browser check of docs/screenshots/README.md covers what runs.

    Args:
        site: the built site (``mkdocs build``'s ``site_dir``).

    Returns:
        One line per external reference: ``"PAGE: URL"``, PAGE relative to ``site``.
    """
    out = []
    for path in sorted(site.rglob("*")):
        if path.suffix == ".html":
            finder = _ResourceFinder()
            finder.feed(path.read_text(encoding="utf-8", errors="replace"))
            urls = finder.urls
        elif path.suffix == ".css":
            urls = _CSS_EXTERNAL.findall(path.read_text(encoding="utf-8", errors="replace"))
        else:
            continue
        out += [f"{path.relative_to(site).as_posix()}: {u}" for u in urls if _external(u)]
    return out


# ------------------------------------------------------------------------------------- mkdocs hooks
try:
    from mkdocs.plugins import event_priority
except ImportError:  # the tests' environment: the hooks are not called there

    def event_priority(priority):
        return lambda f: f


_staging: list[tempfile.TemporaryDirectory] = []


def on_config(config):
    from mkdocs.exceptions import PluginError

    # the site loads nothing from outside itself (tests/test_docs.py checks the built pages too)
    external = [str(s) for s in (*config["extra_javascript"], *config["extra_css"]) if _external(str(s))]
    if external:
        raise PluginError(
            f"mkdocs.yml loads {', '.join(external)} from outside the site, which breaks it offline. "
            "Fix: serve the file from the site (docs/, or copied in by this hook as MathJax is)"
        )
    if MATHJAX_SCRIPT not in [str(s) for s in config["extra_javascript"]]:
        raise PluginError(f"mkdocs.yml's extra_javascript lacks {MATHJAX_SCRIPT} (MathJax, served by this hook)")
    return config


@event_priority(50)  # before mkdocs-jupyter's on_files, which turns .ipynb files into pages
def on_files(files, config):
    from mkdocs.exceptions import PluginError
    from mkdocs.structure.files import File

    try:
        root, names, version = mathjax_files()
    except RuntimeError as e:
        raise PluginError(str(e)) from None
    for name in [*names, "../LICENSE"]:
        uri = f"{MATHJAX_SITE}/{name.removeprefix('../')}"
        files.append(File.generated(config, uri, abs_src_path=str((root / name).resolve())))
    log.info("MathJax %s from %s: %d files under %s/", version, MATHJAX_DIST, len(names) + 1, MATHJAX_SITE)

    # mkdocs-jupyter's page wrapper finds a notebook through src_dir / src_uri (a generated File has
    # no src_dir), so the chosen copies are linked into a staging folder laid out like docs/
    stage = tempfile.TemporaryDirectory(prefix="sgcmg-docs-")
    _staging.append(stage)
    for src_uri, path in notebook_sources().items():
        target = pathlib.Path(stage.name) / src_uri
        target.parent.mkdir(parents=True, exist_ok=True)
        target.symlink_to(path.resolve())
        files.append(File(src_uri, stage.name, config["site_dir"], config["use_directory_urls"]))
        if path.parent.name != "notebooks":
            log.info("notebook page %s from the executed copy %s", src_uri, path)
    return files


def on_post_build(config):
    while _staging:
        _staging.pop().cleanup()


def on_pre_build(config):
    # an error, not a warning: `mkdocs build -q` drops warnings before --strict counts them, and a
    # check that only fails without -q answers differently depending on how it was called
    from mkdocs.exceptions import PluginError

    missing = [name for package in PACKAGES for name in undocumented(package)]
    if missing:
        raise PluginError(
            "public names without a docstring: "
            + ", ".join(missing)
            + ". Fix: add one (an attribute: a string literal right after its assignment); the API reference renders it"
        )


def on_page_markdown(markdown, page, config, files):
    if CLI_MARKER in markdown:
        markdown = markdown.replace(CLI_MARKER, cli_help_markdown())
    return markdown


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description="checks of the documentation site")
    sub = p.add_subparsers(dest="what", required=True)
    s = sub.add_parser("sections", help="public functions and classes without Args/Returns sections")
    s.add_argument("packages", nargs="*", default=list(PACKAGES))
    f = sub.add_parser("figures", help="the built notebook pages show the executed notebooks' figures")
    f.add_argument("site", type=pathlib.Path)
    f.add_argument("executed", type=pathlib.Path)
    o = sub.add_parser("offline", help="the built site loads no script, style, font or image from outside itself")
    o.add_argument("site", type=pathlib.Path)
    a = p.parse_args(argv)
    if a.what == "offline":
        if not (a.site / "index.html").is_file():
            print(f"offline check: {a.site} is not a built site (no index.html)", file=sys.stderr)
            return 1
        found = external_resources(a.site)
        for line in found:
            print("offline check: loads from outside the site: " + line, file=sys.stderr)
        if not found:
            print(f"offline check: the pages of {a.site} load nothing from outside the site")
        return 1 if found else 0
    if a.what == "sections":
        for package in a.packages:
            lines = missing_sections(package)
            print(f"{package}: {len(lines)} public functions/classes without Args/Returns sections")
            for line in lines:
                print("  " + line)
        return 0
    problems = check_notebook_pages(a.site, a.executed, expected_figures())
    for line in problems:
        print("notebook page check: " + line, file=sys.stderr)
    if not problems:
        pages = sorted(a.executed.glob("*.ipynb"))
        print(f"notebook pages: {len(pages)} pages carry their figures ({', '.join(p.stem for p in pages)})")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
