import pandas as pd

from analysis.report_builder import ReportBuilder


def test_sections_land_in_order_with_their_files(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    report = ReportBuilder(tmp_path, title="A <report>")
    report.add_title()
    report.add_banner("SIMULATED <participants>")
    report.add_section("Table")
    report.add_table(pd.DataFrame({"x": [1.0, 2.0]}), caption="numbers")
    report.add_csvs({"numbers.csv": pd.DataFrame({"x": [1, 2]})})
    fig, ax = plt.subplots()
    ax.plot([0, 1])
    png = report.add_figure(fig, "line", alt="a line", formats=("png", "pdf"))
    report.add_list("Notes", [])
    report.add_list("Warnings", ["a < b"])
    report.finish(footer_html="<p>end</p>")
    page = (tmp_path / "report.html").read_text()
    order = [
        page.index(x)
        for x in (
            "<h1>A &lt;report&gt;",
            "SIMULATED &lt;",
            "<h2>Table",
            "a line",
            "a &lt; b",
            "<p>end",
        )
    ]
    assert order == sorted(order)
    assert "<h2>Notes" not in page  # an empty list adds nothing
    assert "data:image/png;base64," in page and png == "line.png"
    assert report.files == ["numbers.csv", "line.png", "line.pdf", "report.html"]
    assert all((tmp_path / f).is_file() for f in report.files)
