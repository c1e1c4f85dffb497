"""The sub-commands of `reactor-sim`, a module each (reactor_sim.tools.cli registers them)."""
