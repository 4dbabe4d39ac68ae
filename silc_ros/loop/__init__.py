"""The closed loop: the between-layer controller state and the headless simulator."""
