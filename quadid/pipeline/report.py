"""The run report: one self-contained HTML page (inline style, no scripts) beside its PNGs."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jinja2

_TEMPLATE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>quadid run {{ run.id }}</title>
<style>
body { font-family: system-ui, sans-serif; max-width: 72rem; margin: 2rem auto; padding: 0 1rem; color: #222; }
h1 { font-size: 1.6rem; } h2 { font-size: 1.25rem; border-bottom: 1px solid #ccc; padding-bottom: .2rem; margin-top: 2rem; }
table { border-collapse: collapse; margin: .5rem 0 1rem; font-size: .9rem; }
th, td { border: 1px solid #ccc; padding: .25rem .5rem; text-align: left; vertical-align: top; }
th { background: #f3f3f3; }
td.num { text-align: right; font-variant-numeric: tabular-nums; }
.proved { color: #17612a; font-weight: 600; } .violated { color: #a11; font-weight: 600; }
.unknown { color: #8a5a00; font-weight: 600; }
img { max-width: 100%; border: 1px solid #ddd; margin: .5rem 0; }
.note { color: #555; font-size: .9rem; }
code { background: #f6f6f6; padding: 0 .2rem; }
</style>
</head>
<body>
<h1>quadid run {{ run.id }}</h1>
<p class="note">quadid {{ run.package_version }}, started {{ run.started_utc }}, analysis {{ "%.1f"|format(run.analysis_s) }} s.
Nominal model: <code>{{ run.nominal }}</code>.</p>

<h2>Verdicts</h2>
<table>
<tr><th>model</th><th>controller</th><th>monitor</th><th>initial set [rad/s]</th><th>verdict</th><th>reason</th><th>vbat range [V]</th>
<th>time [s]</th><th>symbolic states</th><th>bounds p, q, r [rad/s]</th></tr>
{% for v in verdicts %}
<tr><td>{{ v.model }}</td><td>{{ v.controller }}</td><td>{{ v.monitor }}</td><td>{{ v.x0 }}</td>
<td class="{{ v.verdict }}">{{ v.verdict }}</td><td>{{ v.reason }}</td>
<td>{{ v.vbat_range | rangefmt }}</td>
<td class="num">{{ "%.3f"|format(v.time_s) }}</td><td class="num">{{ v.symbolic_states }}</td>
<td>{% for name in ["p", "q", "r"] %}{% if v.bounds and name in v.bounds %}{{ name }}: {{ v.bounds[name] | rangefmt }}<br>{% endif %}{% endfor %}</td></tr>
{% endfor %}
</table>
{% if verdict_note %}<p class="note">{{ verdict_note }}</p>{% endif %}
{% for img in verdict_plots %}<img src="{{ img.src }}" alt="{{ img.alt }}">{% endfor %}

<h2>Logs</h2>
{% for log in logs %}
<h3>{{ log.path }}</h3>
<p class="note">{{ log.format }}, {{ "%.2f"|format(log.duration_s) }} s, sha256 <code>{{ log.sha256[:16] }}</code>,
{{ log.issues | length }} issue(s){% for i in log.issues %}; {{ i.kind }}: {{ i.message }}{% endfor %}</p>
<table><tr><th>stream</th><th>rows</th><th>rate [Hz]</th><th>columns</th></tr>
{% for s in log.streams %}
<tr><td>{{ s.name }}</td><td class="num">{{ s.rows }}</td><td class="num">{{ "%.1f"|format(s.rate_hz) }}</td>
<td>{{ s.columns | map(attribute="name") | join(", ") }}</td></tr>
{% endfor %}
</table>
{% endfor %}

{% for section in sections %}
<h2>{{ section.title }}</h2>
{% if section.text %}<p>{{ section.text }}</p>{% endif %}
{% for table in section.tables %}
<table>
<tr>{% for h in table.header %}<th>{{ h }}</th>{% endfor %}</tr>
{% for row in table.rows %}<tr>{% for cell in row %}<td{% if cell is number %} class="num"{% endif %}>{{ cell | cellfmt }}</td>{% endfor %}</tr>{% endfor %}
</table>
{% endfor %}
{% for img in section.images %}<img src="{{ img.src }}" alt="{{ img.alt }}">{% endfor %}
{% endfor %}

<h2>Steps</h2>
<table><tr><th>step</th><th>time [s]</th><th>share</th><th>reused</th></tr>
{% for s in steps %}
<tr><td>{{ s.name }}</td><td class="num">{{ "%.2f"|format(s.seconds) }}</td>
<td class="num">{{ "%.0f"|format(100 * s.seconds / (run.analysis_s or 1)) }} %</td><td>{{ "yes" if s.reused else "no" }}</td></tr>
{% endfor %}
</table>
</body>
</html>
"""


def _rangefmt(value: Any) -> str:
    if not value:
        return "-"
    lo, hi = value
    return f"[{lo:.4g}, {hi:.4g}]"


def _cellfmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    return "-" if value is None else str(value)


def render_report(document: dict[str, Any], out: Path) -> Path:
    """Write ``report.html`` for a run document into ``out``.

    Parameters
    ----------
    document
        Keys ``run``, ``verdicts``, ``verdict_note`` (or ``None``), ``verdict_plots``, ``logs``, ``sections``
        (each with ``title``, optional ``text``, ``tables`` of ``header`` and
        ``rows``, and ``images`` of ``src``/``alt``, paths relative to
        ``out``) and ``steps``.
    out
        The run folder.
    """
    env = jinja2.Environment(autoescape=True, undefined=jinja2.StrictUndefined)
    env.filters["rangefmt"] = _rangefmt
    env.filters["cellfmt"] = _cellfmt
    html = env.from_string(_TEMPLATE).render(**document)
    path = Path(out) / "report.html"
    path.write_text(html)
    return path
