"""The simulation process: the live runner over ``drrl_core.TeleopLoop``, its config, its
recordings and readouts, the lessons, and the child process with its client (the web server's
handle on it). Nothing here imports the web or the view."""
