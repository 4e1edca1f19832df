# The two commands: `make mission` (plan, fly and record the paper's P2 mission) and
# `make test` (the whole suite). Both bootstrap through `make setup` (idempotent).
.PHONY: setup mission test test-cluster bench soak clean paper sweep ci-fresh

setup:
	@tools/bootstrap.sh

mission: setup
	./isac mission $(ARGS)

# The suite runs in TEST_PROCS parallel pytest processes (pytest-xdist), each with its own ROS
# domain (tests/conftest.py); a module's tests stay in one process, in file order (--dist
# loadfile). Default: one per core (more processes than cores only make every wait longer).
# TEST_PROCS=0 runs everything in this one process.
TEST_PROCS ?= $(shell nproc)
test: setup
	./isac exec python -m pytest -n $(TEST_PROCS) --dist loadfile $(PYTEST_ARGS)

# Sweeps and studies (missions on a Dask cluster; not in `make test`: the one-cell sweep and study of
# tests/test_cells_tiny.py alone cost ~200 s of the suite's 8-minute budget on 2 cores).
test-cluster: setup
	./isac exec python -m pytest -m cluster tests/test_cells_tiny.py tests/test_study.py tests/test_sweep.py $(PYTEST_ARGS)

# `make test` in a fresh clone of HEAD with a fresh venv (what a new machine sees); see tools/ci-fresh.sh.
ci-fresh:
	tools/ci-fresh.sh $(PYTEST_ARGS)

bench: setup
	./isac exec python bench/run_all.py

# Back-to-back quick missions for SOAK_MINUTES beside a long-lived beamformer and Dask worker:
# growth of RSS, fds, threads per mission, leftovers, every bag decoded (docs/BENCHMARKS.md "Soak").
SOAK_MINUTES ?= 60
SOAK_OUT ?= out/soak-$(shell date +%Y%m%d-%H%M%S)
soak: setup
	./isac exec python bench/soak.py --minutes $(SOAK_MINUTES) --out $(SOAK_OUT)

clean:
	rm -rf ros2_ws/build ros2_ws/install ros2_ws/log .venv .venv-lock

# The paper's figures: P0, P1, P2 missions on the paper scenario, then Figs. 5, 6, 8 side by side.
paper: setup
	./isac mission --scheme P0 --out out/paper/P0 $(ARGS)
	./isac mission --scheme P1 --out out/paper/P1 $(ARGS)
	./isac mission --scheme P2 --out out/paper/P2 $(ARGS)
	./isac compare out/paper/P0 out/paper/P1 out/paper/P2 --out out/paper
	./isac table out/paper/P0 out/paper/P1 out/paper/P2 --out docs/results.md --title "Results (paper scenario, make paper)"

sweep: setup
	./isac sweep --out out/sweep $(ARGS)
