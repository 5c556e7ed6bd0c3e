"""The results core: one place for the rules that turn scored tests into verdicts."""
