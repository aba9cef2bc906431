"""Monte-Carlo campaigns: many scenarios drawn from a spec, every controller on every draw, on Dask.

``mpcbook campaign SPEC.toml --out DIR [--workers K] [--scheduler tcp://HOST:PORT]`` (``docs/campaigns.md``).
One module per concept:

* :mod:`.spec`: the spec file, its keys and their validation, the campaign's fingerprint;
* :mod:`.roadframe`: positions in road coordinates (arc length, lateral offset);
* :mod:`.draws`: the values of each draw and the scenario it gives;
* :mod:`.layout`: the campaign folder's files, written atomically;
* :mod:`.runner`: the Dask tasks, resuming, Ctrl-C and lost workers;
* :mod:`.summary`: success rates with Wilson intervals, clearance and step-time distributions;
* :mod:`.report`: ``report.md`` and its figures.

Dask (``dask[distributed]``) is the optional extra ``campaign``; only :mod:`.runner` needs it, when
it runs.
"""

from .draws import apply_draw, draw
from .runner import DaskMissing, execute_run, run_campaign
from .spec import VARY_KEYS, CampaignSpec, SpecError, load_spec
from .summary import summarize_campaign, wilson_interval

__all__ = ["CampaignSpec", "SpecError", "VARY_KEYS", "load_spec", "draw", "apply_draw",
           "run_campaign", "execute_run", "DaskMissing", "summarize_campaign", "wilson_interval"]
