"""The validation study: how close in-betweens come to held-out simulations (clfluid.validation.metrics, the validate stage)."""
