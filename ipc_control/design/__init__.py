"""Controller design: the linear model, the LMI synthesis, its inputs and checks, gain files."""
