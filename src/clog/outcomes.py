"""Outcome codes shared by both models (stored as small integers)."""

JAMMED = 0
FLOWED = 1
TIMEOUT = 2
UNSTABLE = 3

NAMES = {JAMMED: "jammed", FLOWED: "flowed", TIMEOUT: "timeout", UNSTABLE: "unstable"}
CODES = {v: k for k, v in NAMES.items()}
