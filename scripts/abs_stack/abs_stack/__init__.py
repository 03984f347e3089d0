"""The Python behind the stack's shell entry points: recording, run orchestration, run summary
and figures, replay.  Run with the project venv (scripts/env.sh).
"""
