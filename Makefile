# The two commands of the README:
#   make run    set everything up (system libraries, .venv, package) and run the pipeline
#   make test   the same set-up, then the test suite
VENV  ?= .venv
CORES ?= 2
SMK    = $(VENV)/bin/snakemake --cores $(CORES)

.PHONY: setup run test lint report exercise bench clean
setup:
	@scripts/bootstrap.sh

run: setup
	$(SMK)

test: setup
	$(VENV)/bin/python -m pytest

lint: setup
	$(VENV)/bin/snakemake --lint
	$(VENV)/bin/python -m pyflakes mlspipe tests benchmarks

report: run
	$(SMK) --report report.html

exercise: setup
	$(SMK) --configfile config/exercise.yaml

bench: setup
	for b in benchmarks/bench_*.py; do $(VENV)/bin/python $$b || exit 1; done

clean:
	rm -rf results logs benchmarks-out .snakemake report.html
