"""Read and validate a campaign table (yade-batch format) before anything runs. Pure Python.

A campaign table is a ``yade-batch`` table: the first non-blank line names the columns, every
further non-blank line is one case; ``#`` starts a comment; ``=`` repeats the previous line's
value; values are Python literals -- numbers, quoted strings, True/False/None, ``inf``/``nan``, lists
and tuples of these -- read as data by :mod:`tubeflow.core.literal` before anything runs (YADE's own
reader would ``eval`` them: a table passes to YADE only once every value is proven a literal). Columns are scene parameter names (``--list-params``)
plus the run-control columns ``description`` (required: the case name, its log name),
``preset``, ``out``, ``stage`` (``'discharge'`` or ``'all'``), ``material`` and yade-batch's
``!THREADS``. Line numbers are the file's, as yade-batch and ``YADE_BATCH`` count them.

:func:`read_campaign` returns the cases or raises :class:`CampaignTableError` holding one
message per bad line (``TABLE:LINE (description): parameter 'x': value ... allowed ...``).
A campaign line runs exactly one orifice; lines that share ``out`` share its fill
(``OUT/fill``) and must therefore share every fill parameter (:func:`tubeflow.core.params.fill_hash`).
"""
from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field
from typing import Any, Dict, List, Optional, Tuple

from tubeflow.core import params as P
from tubeflow.core.literal import LiteralError, parse_literal
from tubeflow.core.runfiles import orifice_run_name

#: run-control columns a campaign table may carry (besides scene parameters)
CONTROL_COLUMNS = ("description", "preset", "out", "stage", "material")
THREADS_COLUMNS = ("!THREADS", "!OMP_NUM_THREADS")
CAMPAIGN_STAGES = ("discharge", "all", "")   # '': the command line decides (SLURM)
_DESCRIPTION_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.+-]*$")


class CampaignTableError(ValueError):
    """The table has bad lines; ``messages`` holds one line of text per bad table line."""

    def __init__(self, messages: List[str], n_lines: int):
        self.messages = messages
        self.n_lines = n_lines
        super().__init__("\n".join(messages))


@dataclass
class Case:
    """One table line = one discharge run ``OUT/orifice_<D_o>``."""
    table: str
    lineno: int
    description: str
    text: Dict[str, str]                   # the line's values as written (after '=')
    explicit: Dict[str, Any] = field(default_factory=dict)   # evaluated scene-parameter columns
    preset: str = "quick"
    out: str = ""                          # absolute
    stage: str = "discharge"
    material: str = ""                     # absolute, or '' for none
    threads: int = 1
    params: Dict[str, Any] = field(default_factory=dict)

    @property
    def where(self) -> str:
        return f"{os.path.basename(self.table)}:{self.lineno} ({self.description})"

    @property
    def orifice(self) -> float:
        return self.params["orifice_diameters"][0]

    @property
    def run_dir(self) -> str:
        return os.path.join(self.out, orifice_run_name(self.orifice))

    @property
    def fill_dir(self) -> str:
        return os.path.join(self.out, "fill")

    @property
    def fill_hash(self) -> str:
        return P.fill_hash(self.params)

    def set_args(self) -> List[str]:
        """The same case as command-line options (``--preset ... --set k=v ...``)."""
        args = ["--preset", self.preset]
        if self.material:
            args += ["--material", self.material]
        for k, v in sorted(self.explicit.items()):
            args += ["--set", f"{k}={v!r}"]
        return args


# ------------------------------------------------------------------------------ reading
def read_rows(path: str) -> Tuple[int, List[str], List[Tuple[int, List[str]]]]:
    """(header line number, column names, [(line number, fields)]) as yade's
    ``TableParamReader`` splits them (comments stripped, blank lines skipped but counted)."""
    with open(path) as fh:
        raw = [""] + fh.read().split("\n")
    lines = [re.sub(r"\s*#.*", "", l) for l in raw]
    usable = [i for i in range(len(lines)) if lines[i].strip()]
    if not usable:
        raise CampaignTableError([f"{os.path.basename(path)}: the table is empty (no header line)"], 0)
    head = usable[0]
    return head, lines[head].split(), [(i, lines[i].split()) for i in usable[1:]]


def evaluate(text: str) -> Any:
    """A table value, read as data by the one literal reader (:func:`tubeflow.core.literal.parse_literal`:
    numbers, quoted strings, True/False/None, inf/nan, lists and tuples of these). Nothing is
    evaluated: a value that is not a literal raises :class:`tubeflow.core.literal.LiteralError`. A value
    that passes means the same to YADE's ``readParamsFromTable`` (its ``eval`` of a literal is the
    literal)."""
    return parse_literal(text)


def _allowed(name: str) -> str:
    """The allowed range of a column, for messages."""
    spec = P.SPEC_BY_NAME.get(name)
    if spec is not None:
        if spec.kind == "floatlist":
            return f"allowed: a list of positive numbers in {spec.unit}, e.g. [0.005]"
        if spec.kind == "bool":
            return "allowed: True or False"
        return f"allowed range {spec.range_text()} {spec.unit}".rstrip()
    return {
        "preset": "allowed: one of " + ", ".join(repr(p) for p in P.PRESETS),
        "out": "allowed: a quoted folder path without blanks, e.g. 'runs/c1'",
        "stage": "allowed: one of " + ", ".join(repr(s) for s in CAMPAIGN_STAGES),
        "material": "allowed: '' or a quoted path of an existing material file (JSON)",
        "description": "allowed: a name of letters, digits and _ . + -",
    }.get(name, "allowed: a positive integer" if name in THREADS_COLUMNS else "")


def _differing(a: Dict[str, Any], b: Dict[str, Any], names) -> List[str]:
    """Names whose values differ (a name missing from ``b`` counts as its default)."""
    out = []
    for k in names:
        default = P.SPEC_BY_NAME[k].default if k in P.SPEC_BY_NAME else None
        if a.get(k, default) != b.get(k, default):
            out.append(k)
    return out


def _show(v: Any) -> str:
    return repr(v)


# ------------------------------------------------------------------------------ validation
def _check_line(case: Case, header: List[str], fields: List[str], cwd: str) -> Optional[str]:
    """Fill ``case`` from its fields; return the first problem as one message, or None."""
    if len(fields) != len(header):
        what = (f"no value for column(s) {', '.join(repr(h) for h in header[len(fields):])}"
                if len(fields) < len(header) else f"extra value(s) {fields[len(header):]!r} beyond the last column")
        return (f"{len(fields)} values but the header has {len(header)} columns: {what} "
                f"(allowed: one value per column, blank-separated, no blanks inside a value)")
    for col, text in case.text.items():
        if text == "*":
            return (f"column {col!r}: value '*' (yade-batch's 'default') is not supported by the scene: "
                    f"write the value ({_allowed(col)})")
    values: Dict[str, Any] = {}
    for col, text in case.text.items():
        if col == "description":
            continue
        try:
            values[col] = evaluate(text)
        except LiteralError as exc:
            kind = "parameter" if col in P.SPEC_BY_NAME else "column"
            return f"{kind} {col!r}: {exc} (quote strings; {_allowed(col)})"
    # run control
    preset = values.get("preset", "quick")
    if not isinstance(preset, str) or preset not in P.PRESETS:
        return f"run control 'preset': value {preset!r} is not a preset ({_allowed('preset')})"
    case.preset = preset
    out = values.get("out")
    if not isinstance(out, str) or not out.strip() or re.search(r"\s", out):
        return f"run control 'out': value {out!r} is not a folder path ({_allowed('out')})"
    case.out = os.path.normpath(os.path.join(cwd, out))
    stage = values.get("stage", "discharge")
    if stage not in CAMPAIGN_STAGES:
        return (f"run control 'stage': value {stage!r} is not allowed in a campaign, which runs the fill "
                f"itself ({_allowed('stage')})")
    case.stage = stage
    material = values.get("material", "")
    if material in (None, ""):
        case.material = ""
    elif not isinstance(material, str) or re.search(r"\s", material):
        return f"run control 'material': value {material!r} is not a path ({_allowed('material')})"
    else:
        case.material = os.path.normpath(os.path.join(cwd, material))
        if not os.path.isfile(case.material):
            return (f"run control 'material': value {material!r}: no such file ({case.material}) "
                    f"({_allowed('material')})")
    for col in THREADS_COLUMNS:
        if col in values:
            t = values[col]
            if isinstance(t, bool) or not isinstance(t, int) or t < 1:
                return f"column {col!r}: value {t!r} is not a thread count ({_allowed(col)})"
            case.threads = t
    case.explicit = {k: v for k, v in values.items() if k in P.SPEC_BY_NAME}
    try:
        case.params = P.resolve(preset, case.explicit, case.material or None)
    except P.ParameterError as exc:
        return str(exc)
    if len(case.params["orifice_diameters"]) != 1:
        return (f"parameter 'orifice_diameters': value {case.params['orifice_diameters']!r} lists "
                f"{len(case.params['orifice_diameters'])} orifices, a campaign line runs one case "
                f"(allowed: a list of one diameter, e.g. [0.005]; one line per orifice)")
    return None


def _check_existing(case: Case) -> Optional[str]:
    """Results already in the case's folders must have been made with the same parameters."""
    meta = os.path.join(case.fill_dir, "fill_meta.json")
    if os.path.isfile(meta):
        try:
            with open(meta) as fh:
                m = json.load(fh)
        except (OSError, json.JSONDecodeError) as exc:
            return f"out {case.out!r}: {meta} is unreadable ({exc}); remove it or use another 'out'"
        if m.get("fill_hash") != case.fill_hash:
            old = m.get("parameters", {})
            names = _differing(case.params, old, [s.name for s in P.SPECS if s.fill])
            shown = ", ".join(f"{k} = {_show(case.params[k])} here, {_show(old.get(k))} there" for k in names)
            return (f"out {case.out!r}: the filled state in {case.fill_dir} was made with other fill parameters "
                    f"({shown or 'fill hash differs'}); remove that folder or use another 'out' "
                    f"(allowed: the same fill parameters)")
    stored, source = None, None
    summary = os.path.join(case.run_dir, "summary.json")
    if os.path.isfile(summary):
        try:
            with open(summary) as fh:
                stored, source = json.load(fh).get("parameters"), summary
        except (OSError, json.JSONDecodeError) as exc:
            return f"{summary} is unreadable ({exc}); remove it or use another 'out'"
    elif os.path.isfile(os.path.join(case.run_dir, "samples.h5")):
        stored, source = _h5_parameters(os.path.join(case.run_dir, "samples.h5")), "its samples.h5"
    if stored is not None:
        names = _differing(case.params, stored, sorted(set(case.params) | set(stored)))
        if names:
            shown = ", ".join(f"{k} = {_show(case.params.get(k))} here, {_show(stored.get(k))} there"
                              for k in names)
            return (f"case folder {case.run_dir} holds results made with other parameters ({shown}; from "
                    f"{source}); remove it or use another 'out' (--force does not replace them)")
    return None


def _h5_parameters(path: str) -> Optional[Dict[str, Any]]:
    try:
        from postproc.io import SampleFile, SampleFileError
    except ImportError:  # pragma: no cover - postproc ships with tubeflow
        return None
    try:
        return SampleFile(path).parameters or None
    except (SampleFileError, OSError):
        return None


def read_campaign(path: str, cwd: Optional[str] = None, check_existing: bool = True) -> List[Case]:
    """Every case of the table, validated; raises :class:`CampaignTableError` listing every bad
    line (one message each) before anything runs. Relative ``out``/``material`` paths are
    taken from ``cwd`` (default: the current folder, as for yade-batch jobs)."""
    cwd = os.path.abspath(cwd or os.getcwd())
    name = os.path.basename(path)
    head, header, rows = read_rows(path)
    problems: List[str] = []
    unknown = [h for h in header if h not in P.SPEC_BY_NAME and h not in CONTROL_COLUMNS
               and h not in THREADS_COLUMNS]
    for h in unknown:
        problems.append(f"{name}:{head} (header): unknown column {h!r} (allowed: the scene parameters of "
                        f"--list-params, the run-control columns {', '.join(CONTROL_COLUMNS)}, and !THREADS)")
    if "description" not in header:
        problems.append(f"{name}:{head} (header): no 'description' column ({_allowed('description')}: "
                        f"it names each case and its log)")
    if "out" not in header:
        problems.append(f"{name}:{head} (header): no 'out' column ({_allowed('out')})")
    if len(set(header)) != len(header):
        dup = sorted({h for h in header if header.count(h) > 1})
        problems.append(f"{name}:{head} (header): column(s) {dup} appear twice (allowed: each column once)")
    if problems:
        raise CampaignTableError(problems, len(rows))
    if not rows:
        raise CampaignTableError([f"{name}: no case lines below the header"], 0)
    cases: List[Case] = []
    bad: Dict[int, str] = {}
    previous: Dict[str, str] = {}
    seen_desc: Dict[str, int] = {}
    for lineno, fields in rows:
        text = {}
        for i, col in enumerate(header):
            v = fields[i] if i < len(fields) else ""
            if v == "=":
                v = previous.get(col, "=")
            text[col] = v
        previous = dict(text)
        desc = text.get("description", "")
        case = Case(table=os.path.abspath(path), lineno=lineno, description=desc, text=text)
        if not _DESCRIPTION_RE.match(desc):
            msg = f"run control 'description': value {desc!r} is not a case name ({_allowed('description')})"
        elif desc in seen_desc:
            msg = (f"run control 'description': value {desc!r} is already line {seen_desc[desc]}'s "
                   f"(allowed: a name used once: it names the case's log)")
        else:
            msg = _check_line(case, header, fields, cwd)
        seen_desc.setdefault(desc, lineno)
        if msg:
            bad[lineno] = msg
        cases.append(case)
    # lines sharing 'out' share the fill; two lines must not write the same case folder
    first_of_out: Dict[str, Case] = {}
    first_of_run: Dict[str, Case] = {}
    for c in cases:
        if c.lineno in bad:
            continue
        ref = first_of_out.setdefault(c.out, c)
        if ref is not c and ref.fill_hash != c.fill_hash:
            names = _differing(c.params, ref.params, [s.name for s in P.SPECS if s.fill])
            k = names[0]
            bad[c.lineno] = (f"parameter {k!r}: value {_show(c.params[k])} differs from line {ref.lineno}'s "
                             f"{_show(ref.params[k])} ({', '.join(names)} differ), but both lines write out "
                             f"{c.text['out']} and share its fill (allowed: the same fill parameters as line "
                             f"{ref.lineno}, or another 'out')")
            continue
        other = first_of_run.setdefault(c.run_dir, c)
        if other is not c:
            bad[c.lineno] = (f"parameter 'orifice_diameters': value {c.params['orifice_diameters']!r} with out "
                             f"{c.text['out']} writes the same case folder as line {other.lineno} "
                             f"({c.run_dir}) (allowed: each orifice once per 'out')")
            continue
        if check_existing:
            msg = _check_existing(c)
            if msg:
                bad[c.lineno] = msg
    if bad:
        by_line = {c.lineno: c for c in cases}
        raise CampaignTableError([f"{by_line[l].where}: {m}" for l, m in sorted(bad.items())], len(rows))
    return cases
