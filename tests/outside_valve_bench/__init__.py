"""A third outside tester's bench simulator of the exhaust valve (issue 19), kept as it wrote
it: `bench.simulate(cases.CASES[name], seed, path)` writes a record (10 kHz, 0.5 s: its own
drive, position loop and logger from the plant file's physics and the README alone)."""
