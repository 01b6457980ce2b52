"""XLA-specific techniques the equations use, kept out of the physics.

Each leaves the numbers as the plain expression would give them and only changes how XLA
compiles them:
- `sincos`: sin and cos of one angle from one shared range reduction.
- `fusion_barrier`: a value computed once behind a conditional instead of fused into each
  consumer.
- `product`: a product with a known-zero factor left out at trace time.
- `linalg`: closed-form inverses and solves of small symmetric matrices.
"""
