"""The key reference (``docs/keys.md``), generated from the typed schemas and the YAML options of ``conf/``.

Every key a user types (``system.pupil_px=48``, ``study.n_screens=5``,
``executor.jobs=8``) is a field of a dataclass: those of
:mod:`pipeline.config` and each study's config (``studies/<name>.py``). A
field's description is its comment in the source: the one on its line
(continued on the comment lines below it that are indented to line up with
it), or, for a field with none, the comment lines directly above it. Its
unit is read from that comment where the comment names one. Defaults come
from the schemas merged with the YAML options as Hydra composes them:
``conf/system/*.yaml``, ``conf/executor/*.yaml``, ``conf/study/<name>.yaml``
and the per-study sizes of each scale, ``conf/study_scale/<study>_<scale>.yaml``.

``python -m pipeline keys`` prints the reference; ``python -m pipeline keys
out=docs/keys.md`` rewrites the committed one.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import inspect
import io
import re
import sys
import textwrap
import tokenize
import typing
from pathlib import Path

from omegaconf import OmegaConf

import conf
from pipeline.config import Config, ExecutorConfig, MaskConfig, ScaleConfig, SystemConfig

#: The folder of the YAML options (the ``conf`` package Hydra reads).
CONF = Path(conf.__file__).resolve().parent

#: The command that regenerates ``docs/keys.md``.
REGENERATE = "python -m pipeline keys out=docs/keys.md"

#: The scales, smallest first (the options of ``conf/scale/``, in this order where they are these three).
SCALE_ORDER = ("smoke", "quick", "paper")

#: Unit phrases a field's comment may name, longest first: at the comment's start, after ``, `` or in ``(...)``.
UNITS = ("pixels per lambda/D", "fraction of the diameter", "telescope diameters", "pupil diameters",
         "iteration-equivalents", "photo-electrons per frame", "photons per frame", "times Nyquist", "rad / rad",
         "rad rms", "lambda/D", "pitches", "degrees", "metres", "seconds", "pixels", "frames", "m/s", "rad", "Hz", "px",
         "m", "s")

_UNIT_RE = re.compile(r"(?:^|, |\()(" + "|".join(re.escape(u) for u in UNITS) + r")(?![\w/])")


# -- descriptions, read from the source ------------------------------------------------------------------------


@functools.lru_cache(maxsize=None)
def _source(path: str) -> tuple[ast.Module, dict]:
    """A module's syntax tree and its comments: line -> (text after ``#``, whether code precedes it)."""
    text = Path(path).read_text()
    comments = {}
    for tok in tokenize.generate_tokens(io.StringIO(text).readline):
        if tok.type == tokenize.COMMENT:
            comments[tok.start[0]] = (tok.string[1:], bool(tok.line[:tok.start[1]].strip()))
    return ast.parse(text, filename=path), comments


def _class_node(cls) -> tuple[ast.ClassDef, dict]:
    tree, comments = _source(inspect.getsourcefile(cls))
    for node in ast.walk(tree):
        if isinstance(node, ast.ClassDef) and node.name == cls.__name__:
            return node, comments
    raise LookupError(f"{cls.__qualname__}: no class statement in {inspect.getsourcefile(cls)}")


def _join(parts) -> str:
    return " ".join(" ".join(parts).split())


def own_comments(cls) -> dict[str, str]:
    """The descriptions of the fields ``cls`` itself declares, from their comments (empty where none).

    Parameters
    ----------
    cls : type
        A dataclass.

    Returns
    -------
    dict[str, str]
        Field name -> its comment: the one on the field's line(s), continued
        on the comment-only lines right below it whose text is indented (it
        lines up with the comment above); for a field with no such comment,
        the block of comment lines directly above it. A block above a field
        that has its own comment heads a section and describes no field.
    """
    node, comments = _class_node(cls)
    out: dict[str, list[str]] = {}
    previous, previous_end = None, None
    for stmt in node.body:
        if not (isinstance(stmt, ast.AnnAssign) and isinstance(stmt.target, ast.Name)):
            previous = None
            continue
        name = stmt.target.id
        trailing = [comments[n][0].strip() for n in range(stmt.lineno, stmt.end_lineno + 1)
                    if n in comments and comments[n][1]]
        above, n = [], stmt.lineno - 1
        while n in comments and not comments[n][1]:
            above.insert(0, (n, comments[n][0]))
            n -= 1
        # indented comment lines right after the previous field's comment continue it
        while (above and previous is not None and out.get(previous) and above[0][0] == previous_end + 1
               and above[0][1].startswith("  ")):
            out[previous].append(above.pop(0)[1].strip())
            previous_end += 1
        out[name] = trailing or [text.strip() for _, text in above]
        previous, previous_end = name, stmt.end_lineno
    return {k: _join(v) for k, v in out.items()}


def _summary(doc: str | None) -> str:
    """A docstring's first line (``code`` in reST written as markdown's `code`)."""
    if not doc:
        return ""
    paragraph = inspect.cleandoc(doc).split("\n\n")[0].replace("``", "`")
    return _join([paragraph]) if "\n" not in paragraph else paragraph.split("\n")[0].strip()


def study_summary(study) -> str:
    """One line on a study, from its module's docstring.

    Parameters
    ----------
    study : pipeline.campaign.study.Study
        An entry of :data:`studies.REGISTRY`.

    Returns
    -------
    str
        The docstring's first paragraph when it is one line; otherwise that
        paragraph up to its first ``: `` outside parentheses (its title).
    """
    doc = sys.modules[study.schema.__module__].__doc__ or ""
    paragraph = inspect.cleandoc(doc).split("\n\n")[0]
    if "\n" not in paragraph:
        return paragraph.strip()
    text, depth = _join([paragraph]), 0
    for i, ch in enumerate(text):
        depth += (ch == "(") - (ch == ")")
        if depth == 0 and text.startswith(": ", i):
            return text[:i]
    return text


def _docstring(cls) -> str:
    """The first line of a class's own docstring (not the signature ``dataclass`` writes where it has none)."""
    doc = cls.__dict__.get("__doc__") or ""
    return "" if doc.startswith(f"{cls.__name__}(") else _summary(doc)


def descriptions(cls) -> dict[str, str]:
    """Every field of the dataclass ``cls`` -> its description, a field without a comment taking its base's.

    A field whose type is a dataclass (a nested group) without a comment is
    described by that class's docstring's first line.
    """
    out: dict[str, str] = {}
    for base in reversed(cls.__mro__):
        if dataclasses.is_dataclass(base) and base is not object:
            out.update({k: v for k, v in own_comments(base).items() if v})
    hints = typing.get_type_hints(cls)
    for f in dataclasses.fields(cls):
        if not out.get(f.name) and dataclasses.is_dataclass(hints.get(f.name)):
            out[f.name] = _docstring(hints[f.name])
    return {f.name: out.get(f.name, "") for f in dataclasses.fields(cls)}


def unit(description: str) -> str:
    """The unit a description names (see :data:`UNITS`), or ``""``."""
    m = _UNIT_RE.search(description)
    return m.group(1) if m else ""


# -- the rows ----------------------------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Row:
    """One key of the reference."""

    key: str            # the full path as typed on the command line, e.g. system.mask.kind
    type: str           # the field's annotation, e.g. Optional[List[float]]
    description: str
    owner: type         # the dataclass that declares the field
    field: str


def _annotation(cls, name: str) -> str:
    for base in cls.__mro__:
        ann = base.__dict__.get("__annotations__", {})
        if name in ann:
            a = ann[name]
            return a if isinstance(a, str) else getattr(a, "__name__", repr(a))
    return ""


def rows(cls, prefix: str = "") -> list[Row]:
    """The leaf keys of the dataclass ``cls`` (nested dataclasses walked), with ``prefix`` before each.

    Parameters
    ----------
    cls : type
        A dataclass (a schema).
    prefix : str
        What comes before its fields' names, e.g. ``"study."``.

    Returns
    -------
    list of Row
        In declaration order; a dict-typed field (``system.fft_plan``) is one key.
    """
    hints, desc, out = typing.get_type_hints(cls), descriptions(cls), []
    for f in dataclasses.fields(cls):
        if dataclasses.is_dataclass(hints[f.name]):
            out.extend(rows(hints[f.name], f"{prefix}{f.name}."))
        elif hints[f.name] is not typing.Any:
            out.append(Row(prefix + f.name, _annotation(cls, f.name), desc[f.name], cls, f.name))
    return out


def schema_fields(cls, seen=None) -> list[tuple[type, str, str]]:
    """Every field of ``cls`` and of the dataclasses nested in it: (class, field, description)."""
    seen = set() if seen is None else seen
    if cls in seen:
        return []
    seen.add(cls)
    hints, desc, out = typing.get_type_hints(cls), descriptions(cls), []
    for f in dataclasses.fields(cls):
        out.append((cls, f.name, desc[f.name]))
        if dataclasses.is_dataclass(hints[f.name]):
            out.extend(schema_fields(hints[f.name], seen))
    return out


# -- values, from the schemas and conf/ --------------------------------------------------------------------------


def _yaml(path: Path) -> dict:
    data = OmegaConf.to_container(OmegaConf.load(path), resolve=False)
    data.pop("defaults", None)
    return data


def options(group: str) -> dict[str, str]:
    """The options of a config group (``conf/<group>/*.yaml``) -> the first sentence of each file's comment.

    The comment is the file's leading ``#`` lines (a ``@package`` line and
    the indented example lines left out), up to its first ``. `` or ``; ``.
    """
    out = {}
    names = sorted(p.stem for p in (CONF / group).glob("*.yaml"))
    if group == "scale" and set(names) == set(SCALE_ORDER):
        names = list(SCALE_ORDER)
    for name in names:
        lines = []
        for line in (CONF / group / f"{name}.yaml").read_text().splitlines():
            if not line.startswith("#"):
                break
            text = line[1:]
            if text.strip().startswith("@package") or text.startswith("  "):
                continue
            lines.append(text.strip())
        text = _join(lines)
        cut = [i for i in (text.find(". "), text.find("; ")) if i >= 0]
        out[name] = (text[:min(cut) + 1] if cut else text).rstrip(";")
    return out


def default_options() -> dict[str, str]:
    """The option ``conf/config.yaml``'s defaults list picks per group (system: seal, scale: quick, ...)."""
    out = {}
    for entry in OmegaConf.to_container(OmegaConf.load(CONF / "config.yaml"), resolve=False)["defaults"]:
        if isinstance(entry, dict):
            for group, value in entry.items():
                if " " not in group and "${" not in str(value):
                    out[group] = value
    return out


def _values(schema, *layers) -> dict:
    cfg = OmegaConf.structured(schema)
    for layer in layers:
        cfg = OmegaConf.merge(cfg, layer)
    return OmegaConf.to_container(cfg, resolve=False)


def _get(values: dict, key: str):
    for part in key.split("."):
        values = values[part]
    return values


def _number(v: float) -> str:
    if v != 0 and (abs(v) >= 1e5 or abs(v) < 1e-3):
        mantissa, exponent = f"{v:.6e}".split("e")
        return f"{mantissa.rstrip('0').rstrip('.')}e{int(exponent)}"
    return repr(v)


def fmt(v) -> str:
    """A value as one types it on the command line (null, true, [1, 2]; a long list shortened)."""
    if v is None:
        return "null"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return _number(v)
    if isinstance(v, (list, tuple)):
        text = "[" + ", ".join(fmt(x) for x in v) + "]"
        if len(text) > 48 and len(v) > 4:
            text = f"[{fmt(v[0])}, {fmt(v[1])}, …, {fmt(v[-1])}] ({len(v)} values)"
        return text
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k}: {fmt(x)}" for k, x in v.items()) + "}"
    if v == "???":
        return "(required)"
    return str(v) if v != "" else '""'


# -- the document ------------------------------------------------------------------------------------------------


def _code(text: str) -> str:
    return f"`{text}`".replace("|", "\\|") if text else ""


def _prose(text: str) -> str:
    """A description for a table cell: pipes escaped, ``<`` and ``>`` outside code spans as entities."""
    parts = text.split("`")
    for i in range(0, len(parts), 2):
        parts[i] = parts[i].replace("<", "&lt;").replace(">", "&gt;")
    return "`".join(parts).replace("|", "\\|")


def _table(rows_: list[Row], default: dict, columns: dict[str, dict], strip: str = "") -> list[str]:
    """A markdown table: key, type, default, unit, description, then one column per entry of ``columns``
    (its value where it differs from the default; empty otherwise)."""
    head = ["key", "type", "default", "unit", "description"] + list(columns)
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows_:
        key = r.key[len(strip):]
        value = _get(default, key)
        cells = [_code(r.key), _code(r.type), _code(fmt(value)), unit(r.description) or "—", _prose(r.description)]
        for values in columns.values():
            other = _get(values, key)
            cells.append(_code(fmt(other)) if other != value else "")
        out.append("| " + " | ".join(cells) + " |")
    return out


def _flat(values: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in values.items():
        if isinstance(v, dict) and v:
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def study_values(study, scale: str | None = None) -> tuple[dict, dict]:
    """``study=<name>``'s study keys and what the scale sets of the system keys: (study values, system overrides).

    Parameters
    ----------
    study : pipeline.campaign.study.Study
    scale : str or None
        None: the schema's defaults with ``conf/study/<name>.yaml``; a scale:
        those with ``conf/study_scale/<name>_<scale>.yaml`` over them.
    """
    layers = [_yaml(CONF / "study" / f"{study.name}.yaml")]
    system = {}
    path = CONF / "study_scale" / f"{study.name}_{scale}.yaml"
    if scale is not None and path.exists():
        data = _yaml(path)
        layers.append(data.get("study", {}))
        system = data.get("system", {})
    return _values(study.schema, *layers), system


def keys_of(study) -> list[str]:
    """Every key of a run of ``study`` (system, executor, run-wide, the study's), as :func:`document` lists them."""
    return [r.key for r in rows(Config)] + [r.key for r in rows(study.schema, "study.")]


def _wrap(text: str, indent: str = "") -> list[str]:
    return textwrap.wrap(text, 116, initial_indent=indent, subsequent_indent=" " * len(indent),
                         break_long_words=False, break_on_hyphens=False)


def _option_list(group: str, picked: dict) -> list[str]:
    out = []
    for name, text in options(group).items():
        mark = " (the default)" if picked.get(group) == name else ""
        out += _wrap(f"`{group}={name}`{mark}: {text}", "- ")
    return out


def document() -> str:
    """The key reference, markdown: ``docs/keys.md`` as :data:`REGENERATE` writes it."""
    from studies import REGISTRY

    picked = default_options()
    systems = {name: _values(SystemConfig, _yaml(CONF / "system" / f"{name}.yaml")) for name in options("system")}
    executors = {name: _values(ExecutorConfig, _yaml(CONF / "executor" / f"{name}.yaml"))
                 for name in options("executor")}
    scales = list(options("scale"))
    default_system = systems.get(picked.get("system"), _values(SystemConfig))
    default_executor = executors.get(picked.get("executor"), _values(ExecutorConfig))
    other_systems = {f"system={k}": v for k, v in systems.items() if k != picked.get("system")}
    other_executors = {f"executor={k}": v for k, v in executors.items() if k != picked.get("executor")}
    top = _values(Config)
    top["scale"] = {"name": picked.get("scale", top["scale"]["name"])}
    sys_rows = rows(SystemConfig, "system.")

    lines = ["# Configuration keys", ""]
    lines += _wrap("Every key of `python -m pipeline study=<name> key=value ...`, as typed on the command line, with "
                   "its type, default, unit and what it is. This file is generated by `pipeline/report/keys.py` "
                   "from the typed schemas (`pipeline/config.py` and each study's config dataclass in `studies/<name>.py`: a "
                   "key's description is the comment beside, or above, its field) and from the YAML options of "
                   "`conf/`. Do not edit it by hand; regenerate it with")
    lines += ["", "```bash", REGENERATE, "```", ""]
    lines += _wrap("(`tests/report/test_keys.py` fails while it is out of date). The command line itself: "
                   "[command-line.md](command-line.md).")
    lines.append("")
    lines += _wrap("**default**: the value a run gets without naming the key. The defaults list of `conf/config.yaml` "
                   "picks " + ", ".join(f"`{g}={v}`" for g, v in picked.items()) + "; a study's defaults are its "
                   "schema's with `conf/study/<name>.yaml` over them.", "- ")
    lines += _wrap("**Scales override defaults**: the columns " + ", ".join(f"`{s}`" for s in scales) + " of a "
                   "study's table give what `conf/study_scale/<study>_<scale>.yaml` sets instead (an empty cell: "
                   "the default); what those files set of the `system.*` keys follows the table. "
                   "`conf/scale/<scale>.yaml` itself sets only `scale.name`.", "- ")
    lines += _wrap("The columns " + ", ".join(f"`{c}`" for c in list(other_systems) + list(other_executors))
                   + " give what those options (`conf/system/`, `conf/executor/`) set instead of the default.", "- ")
    lines += _wrap("**unit**: as the description names it; — where it names none. `null` is Python's `None`; a long "
                   "list is shown by its ends and its length.", "- ")

    lines += ["", "## system", "", _docstring(SystemConfig), ""] + _option_list("system", picked) + [""]
    lines += _table([r for r in sys_rows if not r.key.startswith("system.mask.")], default_system, other_systems,
                    "system.")
    lines += ["", "## system.mask", ""]
    lines += _wrap(_docstring(MaskConfig) + " The kinds are the entries of `pipeline/optics/mask.py`'s `MASKS`; "
                   "see [sensors.md](sensors.md).")
    lines += [""] + _table([r for r in sys_rows if r.key.startswith("system.mask.")], default_system, other_systems,
                           "system.")
    lines += ["", "## executor", "", _docstring(ExecutorConfig), ""] + _option_list("executor", picked) + [""]
    lines += _table(rows(ExecutorConfig, "executor."), default_executor, other_executors, "executor.")
    lines += ["", "## Run-wide keys", ""]
    lines += _wrap(f"`scale=<name>` sets `scale.name` (`conf/scale/`: {', '.join(scales)}). {_docstring(ScaleConfig)}")
    lines += [""] + _table([r for r in rows(Config) if "." not in r.key or r.key.startswith("scale.")], top, {})
    lines += ["", "## Studies", ""]
    lines += _wrap("`study=<name>` picks a study (`studies/__init__.py`'s `REGISTRY`); its keys are `study.*`. "
                   "`study=all` runs every study in turn, each with its own keys below (an override applies to "
                   "each study that has the key).")
    for name, study in REGISTRY.items():
        default, _ = study_values(study)
        per_scale = {s: study_values(study, s) for s in scales}
        module = study.schema.__module__.replace(".", "/") + ".py"
        lines += ["", f"### study={name}", ""] + _wrap(f"{study_summary(study)} (`{module}`)") + [""]
        lines += _table(rows(study.schema, "study."), default, {s: v for s, (v, _) in per_scale.items()}, "study.")
        sets = []
        for s, (_, system) in per_scale.items():
            changed = {k: v for k, v in _flat(system).items() if _get(default_system, k) != v}
            if changed:
                sets.append(f"`scale={s}`: " + ", ".join(f"`system.{k}={fmt(v)}`" for k, v in changed.items()))
        if sets:
            lines += [""] + _wrap("The scales also set " + "; ".join(sets) + ".")
    return "\n".join(lines).rstrip("\n") + "\n"


def write(out: Path | None = None) -> None:
    """Write :func:`document` to ``out`` (a file), or to stdout when ``out`` is None."""
    text = document()
    if out is None:
        sys.stdout.write(text)
    else:
        out.write_text(text)
