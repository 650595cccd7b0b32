# Example GitHub Actions workflow: run robustness tests on every push, keep the report.
name: robustness
on: [push, pull_request]
jobs:
  robustness:
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - uses: actions/setup-python@v5
        with: {python-version: "3.11"}
      - name: install (CPU torch first, so no CUDA build is pulled)
        run: |
          pip install torch --index-url https://download.pytorch.org/whl/cpu
          pip install robustcheck pytest-xdist
      - name: robustness tests
        env: {CI: "true"}   # derandomises hypothesis: the same shrunk example every run
        run: pytest -n 2 tests/robustness --robustcheck-report robustcheck-report.json --junitxml junit.xml
      - name: on failure, harden the failing agents (exit 1 if any stays unfixed)
        if: failure()
        run: robustcheck fix --from-report robustcheck-report.json --out-dir hardened --json hardened/fix.json
      - uses: actions/upload-artifact@v4
        if: always()
        with: {name: robustcheck-report, path: "robustcheck-report.json\njunit.xml\nhardened/"}
