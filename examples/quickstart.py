"""Counterfactual fault removal from Python, in a few lines (the test suite runs this file).

python examples/quickstart.py
"""

from counterfault import explain, load_scenario

scenario = load_scenario("angle-ripple")  # a built-in name, or the path of your TOML file
result = explain(scenario)  # factual + do(F=0) worlds, simulated together

for branch in result.branches:
    print(
        f"{branch.name:20s} peak T_w {branch.scores['max_Tw_C']:6.2f} degC  events {branch.events}"
    )
for verdict in result.verdicts:
    print("-", verdict.text)
