# Convenience recipes; each wraps one obslearn command and holds no logic of its own.
# `cargo install just`, then `just --list`.

# Run the tests (the same command CI runs).
test:
    cargo test --release

# Run sweeps/NAME.yaml (extra flags go to `obslearn sweep`, e.g. --profile paper --jobs 2).
sweep NAME *ARGS:
    cargo run --release -- sweep sweeps/{{NAME}}.yaml {{ARGS}}

# State of every job of sweeps/NAME.yaml.
status NAME *ARGS:
    cargo run --release -- status sweeps/{{NAME}}.yaml {{ARGS}}

# Gather sweeps/NAME.yaml into parquet tables.
collect NAME *ARGS:
    cargo run --release -- collect sweeps/{{NAME}}.yaml {{ARGS}}

# Gather sweeps/NAME.yaml and write it into the shipped results/ (then commit them).
publish NAME *ARGS:
    cargo run --release -- collect sweeps/{{NAME}}.yaml --publish {{ARGS}}

# Your runs against the shipped results (e.g. --profile quick --runs-dir runs).
compare *ARGS:
    cargo run --release -- compare {{ARGS}}

# Draw figure N (1, 2, 3, 4, transfer, masking, opposite, behaviour).
report N *ARGS:
    cargo run --release -- report --figure {{N}} {{ARGS}}

# Train one learner on level 1 (see `obslearn train --help`).
train *ARGS:
    cargo run --release -- train {{ARGS}}

# Print a level's layout and a sample observation.
show level="1":
    cargo run --release -- world show --level {{level}}

# Oracle and blind-tour reference numbers.
reference:
    cargo run --release -- reference

# Throughput benchmarks.
bench-world:
    cargo run --release -- bench world

bench-train:
    cargo run --release -- bench train

bench-conv:
    cargo run --release -- bench conv

# Against the PyTorch baseline (needs `pip install torch`): one 2-thread job, then a sweep's
# two 1-thread jobs at once, then one job of each framework at the same time (side by side).
bench-pytorch:
    cargo run --release -- bench train --vs-pytorch
    cargo run --release -- bench train --vs-pytorch --jobs 2 --threads 1
    cargo run --release -- bench train --vs-pytorch --side-by-side
