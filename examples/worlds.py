"""Worlds and interventions as plain data, simulated together (the test suite runs this file).

python examples/worlds.py
"""

from counterfault import Exogenous, Fault, SetVariable, SimOptions, World, dc_motor, simulate
from counterfault.control.profiles import Constant, Sine

motor = dc_motor()
p = motor.defaults()
worn = Fault("FMF1", 20 * p["k_r"])  # viscous friction up 20-fold
worlds = [
    World("factual", p, faults=(worn,)),
    World(
        "held", p, faults=(worn,), interventions=(SetVariable("T_w", 350.0),)
    ),  # do(T_w := 350 K)
    World("healthy", p),
]
res = simulate(
    motor,
    worlds,
    exogenous=Exogenous(reference=Sine(1.0, 0.5), load=Constant(0.05)),
    options=SimOptions(duration=2.0),
)
df = res.frame("factual")  # pandas DataFrame: true states, inputs, measurements, reference (SI)
fig = res.plot("factual")  # a matplotlib Figure; fig.savefig("factual.png") writes it
print(df[["t", "theta", "theta_meas", "i_a", "T_w"]].tail(3).to_string(index=False))
print({w: round(res.final(w)["T_w"] - 273.15, 3) for w in res.names})
