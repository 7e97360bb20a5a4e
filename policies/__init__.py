"""Built-in decision makers: Stage 1 servo, geometry expert, diffusion policy, world models."""
