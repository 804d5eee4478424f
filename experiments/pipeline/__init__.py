"""`optigeo pipeline`: the paper's recipe as cached, resumable steps (config, steps, runner)."""
