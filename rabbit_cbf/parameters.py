"""RABBIT's physical parameters: moved to rabbit_model; this re-export is removed by the
import sweep (issue 22, item 7). Import `rabbit_model.parameters` in new code."""

from rabbit_model.parameters import *  # noqa: F401,F403
