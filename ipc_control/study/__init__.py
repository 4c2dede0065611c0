"""The reproduction study: the paper and the designs beyond it on the nonlinear robot."""
