# The two commands: `make mission` (plan, fly and record the paper's P2 mission) and
# `make test` (the whole suite). Both bootstrap through `make setup` (idempotent).
.PHONY: setup mission test bench clean

setup:
	@tools/bootstrap.sh

mission: setup
	./isac mission $(ARGS)

test: setup
	./isac exec python -m pytest $(PYTEST_ARGS)

bench: setup
	./isac exec python bench/run_all.py

clean:
	rm -rf ros2_ws/build ros2_ws/install ros2_ws/log .venv .venv-lock
