"""Studies and report generators of the project (not installed): they write docs/ and
measure choices; run them with ``python -m tools.<name>`` from the repository.
"""
