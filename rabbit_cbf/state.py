"""The state layout: moved to rabbit_model; this re-export is removed by the import sweep
(issue 22, item 7). Import `rabbit_model.state` in new code."""

from rabbit_model.state import *  # noqa: F401,F403
