# Convenience recipes; each wraps one obslearn command and holds no logic of its own.

# Run the tests (the same command CI runs).
test:
    cargo test --release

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
