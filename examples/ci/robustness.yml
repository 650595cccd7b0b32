# Example GitHub Actions workflow: run robustness tests on every push, keep the report, and
# harden the failing agents. Copy it to .github/workflows/robustness.yml in your own
# repository, with your robustness tests in tests/robustness/ (see examples/).
name: robustness
on: [push, pull_request]
env:
  # where robustcheck comes from: a git URL (as here), or a wheel you built and committed
  # (`pip wheel . --no-deps -w dist` in a robustcheck checkout), e.g. dist/pytest_robustcheck-0.2.0-py3-none-any.whl
  ROBUSTCHECK: "pytest-robustcheck[plot] @ git+https://github.com/OWNER/robustcheck"
jobs:
  robustness:
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with: {python-version: "3.11"}
      - name: install (the CPU torch first, so that no multi-GB CUDA build is pulled)
        run: |
          pip install torch --index-url https://download.pytorch.org/whl/cpu
          pip install "$ROBUSTCHECK" pytest-xdist
          robustcheck --version
      - name: robustness tests
        env: {CI: "true"}   # derandomises hypothesis: the same shrunk example every run
        run: pytest -n 2 tests/robustness --robustcheck-report robustcheck-report.json --junitxml junit.xml
      - name: on failure, harden the failing agents (exit 1 if any stays unfixed)
        if: failure()
        run: robustcheck fix --from-report robustcheck-report.json --out-dir hardened --json hardened/fix.json
      - uses: actions/upload-artifact@v4
        if: always()
        with: {name: robustcheck-report, path: "robustcheck-report.json\njunit.xml\nhardened/"}
