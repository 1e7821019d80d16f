"""`python -m cli ...`: the same as `vsss ...` (how `vsss serve` starts its worker)."""

from cli import app

app(prog_name="vsss")
