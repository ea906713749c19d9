"""gear-dyn study paper on a coarse grid: every study runs and the report covers them."""

import re


def test_paper_study_writes_every_figure_table_and_finding(run_cli, tmp_path):
    out = tmp_path / 'study'
    r = run_cli('study', 'paper', '--out', out, '--omega', '0.4', '2.2', '0.1',
                '--transient', '200', '--record', '40')
    assert r.returncode == 0, r.stderr
    report = (out / 'report.md').read_text()
    for figure in re.findall(r'!\[[^]]*\]\(([^)]+)\)', report):
        assert (out / figure).stat().st_size > 0, figure
    for heading in ('Forward motion (Fig. 22)', 'Reverse motion (Fig. 23)', 'Table 2',
                    'Table 3', 'Fig. 24', 'Backlash (Figs. 25, 26)', 'Damping (Figs. 27, 28)'):
        assert heading in report
    rows = [line for line in report.splitlines() if line.startswith('| 3.')]
    assert len(rows) >= 15
    assert all(re.search(r'\*\*(agree|partly|disagree|not shown|not compared)\*\*', row)
               for row in rows)
    for study in ('forward', 'reverse', 'b=0.04in', 'zeta=0.05'):
        assert (out / study / 'summary.csv').exists()
