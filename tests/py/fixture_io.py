"""Where a fixture generator's JSON goes: to stdout with the argument `-` (the Rust test that
compares it with the committed fixture runs it so), else into the fixture file."""
import json
import sys


def emit(fixture, path, note=""):
    text = json.dumps(fixture, indent=1) + "\n"
    if sys.argv[1:] == ["-"]:
        sys.stdout.write(text)
    else:
        with open(path, "w") as f:
            f.write(text)
        print(f"wrote {path}{note}")
