# Prints "mean+-std" of a run's eval.json (used by benches/sb3_compare.sh).
import json, sys
d = json.load(open(sys.argv[1]))
print(f"{d['mean']:.1f}+-{d['std']:.1f}")
