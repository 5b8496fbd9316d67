"""Pure loss functions; one module per algorithm family."""
