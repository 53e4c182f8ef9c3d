// The outcome of a sequence as CI and the operator see it: JUnit XML (well-formed, one
// testcase per step, failure and skip counts, escaped text), the HTML report with its error
// table and overlays, and the text error table.
#include "server/console/sequence.hpp"
#include "tests/test_support.hpp"

#include <gtest/gtest.h>

#include <fstream>
#include <regex>
#include <sstream>

namespace sta::console {
namespace {

namespace fs = std::filesystem;
using json = nlohmann::json;

std::string slurp(const fs::path& f) {
  std::ifstream in(f);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// A small XML 1.0 well-formedness check: one root, properly nested and closed elements,
// quoted attributes, no raw '<' or '&' outside markup except known entities. Returns "" when
// well-formed, else what is wrong and where.
std::string xml_problem(const std::string& x) {
  std::vector<std::string> open;
  size_t i = 0, roots = 0;
  auto entity_ok = [&](size_t at) {
    static const std::regex ent("^&(amp|lt|gt|quot|apos|#[0-9]+|#x[0-9a-fA-F]+);");
    return std::regex_search(x.begin() + static_cast<std::ptrdiff_t>(at), x.end(), ent);
  };
  if (x.rfind("<?xml ", 0) == 0) i = x.find("?>") + 2;
  while (i < x.size()) {
    if (x[i] == '&') {
      if (!entity_ok(i)) return "bad entity at " + std::to_string(i);
      ++i;
      continue;
    }
    if (x[i] != '<') {
      if (open.empty() && !std::isspace(static_cast<unsigned char>(x[i]))) return "text outside the root at " + std::to_string(i);
      ++i;
      continue;
    }
    const size_t end = x.find('>', i);
    if (end == std::string::npos) return "unclosed tag at " + std::to_string(i);
    std::string tag = x.substr(i + 1, end - i - 1);
    if (tag.find('<') != std::string::npos) return "'<' inside a tag at " + std::to_string(i);
    i = end + 1;
    if (tag[0] == '/') {
      if (open.empty() || open.back() != tag.substr(1)) return "</" + tag.substr(1) + "> closes nothing open";
      open.pop_back();
      continue;
    }
    const bool self_closing = tag.back() == '/';
    if (self_closing) tag.pop_back();
    const std::string name = tag.substr(0, tag.find_first_of(" \t\n"));
    // Attributes: name="value" with no raw '&' except entities.
    static const std::regex attrs(R"(^[A-Za-z_][\w.-]*(\s+[A-Za-z_][\w.-]*="[^"<]*")*\s*$)");
    if (!std::regex_match(tag, attrs)) return "bad attributes in <" + tag + ">";
    for (size_t a = tag.find('&'); a != std::string::npos; a = tag.find('&', a + 1)) {
      static const std::regex ent("^&(amp|lt|gt|quot|apos);");
      if (!std::regex_search(tag.begin() + static_cast<std::ptrdiff_t>(a), tag.end(), ent)) return "bad entity in <" + name + ">";
    }
    if (open.empty()) ++roots;
    if (!self_closing) open.push_back(name);
  }
  if (!open.empty()) return "<" + open.back() + "> never closed";
  if (roots != 1) return std::to_string(roots) + " root elements";
  return "";
}

TEST(SequenceReportXml, TheCheckerRejectsBrokenXml) {
  EXPECT_EQ(xml_problem("<a><b x=\"1\"/>t &amp; u</a>"), "");
  EXPECT_NE(xml_problem("<a><b></a>"), "");
  EXPECT_NE(xml_problem("<a>x & y</a>"), "");
  EXPECT_NE(xml_problem("<a x=\"<\"></a>"), "");
  EXPECT_NE(xml_problem("<a x=\"\"\"></a>"), "");
  EXPECT_NE(xml_problem("<a/><b/>"), "");
}

StepReport step(const std::string& phase, const std::string& name, bool passed, bool skipped = false,
                const std::string& message = "") {
  StepReport s;
  s.phase = phase;
  s.name = name;
  s.command = "approach";
  s.command_id = "console-x:1";
  s.passed = passed;
  s.skipped = skipped;
  s.message = message;
  s.elapsed_s = 1.25;
  s.outcome = {{"outcome", passed ? "succeeded" : "failed"}, {"error", "bolts < 5 & glove \"lost\""}};
  return s;
}

json error_row(const std::string& vp, double t, bool passed) {
  return {{"step", "approach"},
          {"viewpoint", vp},
          {"status", "ok"},
          {"passed", passed},
          {"error", {{"translation_mm", {t, -0.5 * t, 0.25}}, {"translation_norm_mm", t * 1.2},
                     {"rotation_deg", {0.01, 0.02, -0.03}}, {"rotation_norm_deg", 0.0374}}},
          {"timing_ms", {{"acquisition", 1234.0}, {"localization", 56.0}}}};
}

// setup ok; a step failed (stop_on_failure), the next skipped; teardown ok.
SequenceReport sample_report(const fs::path& overlay_dir) {
  SequenceReport r;
  r.name = "approach <&> \"test\"";
  r.description = "a <b>report</b>";
  r.elapsed_s = 12.5;
  r.steps.push_back(step("setup", "server_alive", true));
  StepReport a = step("step", "approach", false, false, "close: translation error 2.250 mm > 1.500 mm; ");
  a.errors.push_back(error_row("far", 0.0626, true));
  a.errors.push_back(error_row("close", 2.25, false));
  a.errors.push_back({{"step", "approach"}, {"viewpoint", "intermediate"}, {"status", "failed"}});
  fs::create_directories(overlay_dir / "20260101-far");
  std::ofstream(overlay_dir / "20260101-far" / "overlay.png") << "not really a png";
  a.overlays.push_back((overlay_dir / "20260101-far" / "overlay.png").string());
  r.steps.push_back(a);
  r.steps.push_back(step("step", "idle_after", false, true, "skipped: an earlier step failed (stop_on_failure)"));
  r.steps.push_back(step("teardown", "retreat_to_far", true));
  return r;
}

TEST(SequenceReport, FailuresCountFailedAndSkippedSteps) {
  const fs::path dir = test::scratch_dir("console-report-count");
  SequenceReport r = sample_report(dir);
  EXPECT_EQ(r.failures(), 2);
  EXPECT_FALSE(r.passed());
  r.steps[1].passed = true;
  r.steps[2].skipped = false;
  r.steps[2].passed = true;
  EXPECT_EQ(r.failures(), 0);
  EXPECT_TRUE(r.passed());
  // A skipped setup step is not a failure of its own (the failed one before it is).
  r.steps[0].passed = false;
  r.steps.insert(r.steps.begin() + 1, step("setup", "idle_before", false, true));
  EXPECT_EQ(r.failures(), 1);
}

TEST(SequenceReport, JunitIsWellFormedWithOneTestcasePerStepAndTheCounts) {
  const fs::path dir = test::scratch_dir("console-report-junit");
  const fs::path file = dir / "nested" / "junit.xml";
  write_junit(sample_report(dir), file);
  const std::string x = slurp(file);
  ASSERT_FALSE(x.empty());
  EXPECT_EQ(xml_problem(x), "") << x;
  EXPECT_EQ(x.rfind("<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n", 0), 0u);
  const std::string counts = "tests=\"4\" failures=\"1\" skipped=\"1\" time=\"12.500\"";
  EXPECT_NE(x.find("<testsuites name=\"approach &lt;&amp;&gt; &quot;test&quot;\" " + counts + ">"), std::string::npos) << x;
  EXPECT_NE(x.find("<testsuite name=\"approach &lt;&amp;&gt; &quot;test&quot;\" " + counts + ">"), std::string::npos) << x;
  int testcases = 0;
  for (size_t p = x.find("<testcase "); p != std::string::npos; p = x.find("<testcase ", p + 1)) ++testcases;
  EXPECT_EQ(testcases, 4);
  for (const char* tc : {"classname=\"approach &lt;&amp;&gt; &quot;test&quot;.setup\" name=\"server_alive\" time=\"1.250\"",
                         "classname=\"approach &lt;&amp;&gt; &quot;test&quot;.step\" name=\"approach\"",
                         "classname=\"approach &lt;&amp;&gt; &quot;test&quot;.teardown\" name=\"retreat_to_far\""})
    EXPECT_NE(x.find(tc), std::string::npos) << tc;
  EXPECT_NE(x.find("<failure message=\"close: translation error 2.250 mm &gt; 1.500 mm; \">"), std::string::npos) << x;
  EXPECT_NE(x.find("bolts &lt; 5 &amp; glove \\&quot;lost\\&quot;"), std::string::npos) << "the outcome JSON, escaped";
  EXPECT_NE(x.find("<skipped message=\"skipped: an earlier step failed (stop_on_failure)\"/>"), std::string::npos);
  EXPECT_NE(x.find("<system-out>command approach id console-x:1</system-out>"), std::string::npos);
  int failures = 0;
  for (size_t p = x.find("<failure "); p != std::string::npos; p = x.find("<failure ", p + 1)) ++failures;
  EXPECT_EQ(failures, 1);
}

TEST(SequenceReport, JunitOfAPassingRunHasNoFailureElements) {
  const fs::path dir = test::scratch_dir("console-report-junit-pass");
  SequenceReport r;
  r.name = "ok";
  r.steps.push_back(step("step", "ping", true));
  write_junit(r, dir / "junit.xml");
  const std::string x = slurp(dir / "junit.xml");
  EXPECT_EQ(xml_problem(x), "") << x;
  EXPECT_NE(x.find("tests=\"1\" failures=\"0\" skipped=\"0\""), std::string::npos) << x;
  EXPECT_EQ(x.find("<failure"), std::string::npos);
  EXPECT_EQ(x.find("<skipped"), std::string::npos);
}

TEST(SequenceReport, HtmlHasTheVerdictStepsErrorTableAndOverlays) {
  const fs::path dir = test::scratch_dir("console-report-html");
  write_html(sample_report(dir / "archive"), dir / "report");
  const std::string h = slurp(dir / "report" / "index.html");
  ASSERT_FALSE(h.empty());
  EXPECT_EQ(h.rfind("<!DOCTYPE html>", 0), 0u);
  EXPECT_NE(h.find("</html>"), std::string::npos);
  EXPECT_NE(h.find("<h1>approach &lt;&amp;&gt; &quot;test&quot;: FAILED</h1>"), std::string::npos) << h;
  EXPECT_NE(h.find("<p>a &lt;b&gt;report&lt;/b&gt;</p>"), std::string::npos) << "the description is escaped";
  EXPECT_NE(h.find("4 step(s), 2 failure(s), 12.5 s"), std::string::npos);
  for (const char* row : {"<tr class=pass><td class=l>setup</td><td class=l>server_alive</td>",
                          "<tr class=fail><td class=l>step</td><td class=l>approach</td>",
                          "<tr class=skip><td class=l>step</td><td class=l>idle_after</td>",
                          "<tr class=pass><td class=l>teardown</td><td class=l>retreat_to_far</td>"})
    EXPECT_NE(h.find(row), std::string::npos) << row;
  EXPECT_NE(h.find("close: translation error 2.250 mm &gt; 1.500 mm;"), std::string::npos);
  // Error table: the far row passes, the close row fails, intermediate has no truth.
  EXPECT_NE(h.find("<td class=l>far</td><td class=l>ok</td><td>0.063</td><td>-0.031</td><td>0.250</td><td>0.075</td>"),
            std::string::npos) << h;
  EXPECT_NE(h.find("<tr class=fail><td class=l>approach</td><td class=l>close</td>"), std::string::npos);
  EXPECT_NE(h.find("<td colspan=8>no truth</td>"), std::string::npos);
  EXPECT_NE(h.find("<td>1234</td><td>56</td>"), std::string::npos);
  // The overlay is copied next to the report and shown from there.
  EXPECT_TRUE(fs::exists(dir / "report" / "overlays" / "00-20260101-far.png"));
  EXPECT_EQ(slurp(dir / "report" / "overlays" / "00-20260101-far.png"), "not really a png");
  EXPECT_NE(h.find("<img src=\"overlays/00-20260101-far.png\">"), std::string::npos);
}

TEST(SequenceReport, HtmlOfAPassingRunSaysPassed) {
  const fs::path dir = test::scratch_dir("console-report-html-pass");
  SequenceReport r;
  r.name = "ok";
  r.steps.push_back(step("step", "ping", true));
  write_html(r, dir);
  const std::string h = slurp(dir / "index.html");
  EXPECT_NE(h.find("<h1>ok: PASSED</h1>"), std::string::npos);
  EXPECT_NE(h.find("1 step(s), 0 failure(s)"), std::string::npos);
  EXPECT_NE(h.find("as expected"), std::string::npos);
}

TEST(SequenceReport, ErrorTableTextHasARowPerLocalization) {
  const std::string t = error_table_text(sample_report(test::scratch_dir("console-report-text")));
  std::vector<std::string> lines;
  std::istringstream in(t);
  for (std::string l; std::getline(in, l);) lines.push_back(l);
  ASSERT_EQ(lines.size(), 4u) << t;
  EXPECT_NE(lines[0].find("|dT| mm"), std::string::npos);
  EXPECT_EQ(lines[1].rfind("approach       far           ok", 0), 0u) << lines[1];
  EXPECT_NE(lines[1].find("    0.063    -0.031     0.250     0.075"), std::string::npos) << lines[1];
  EXPECT_NE(lines[2].find("    2.250    -1.125     0.250     2.700"), std::string::npos) << lines[2];
  EXPECT_NE(lines[2].find("   0.010    0.020   -0.030    0.037"), std::string::npos) << lines[2];
  EXPECT_NE(lines[3].find("intermediate  failed  (no truth error)"), std::string::npos) << lines[3];
}

// A server's error text is bytes off the wire: invalid UTF-8 in it must not lose the report.
TEST(SequenceReportXml, InvalidUtf8FromTheWireStillWritesTheReport) {
  const fs::path dir = test::scratch_dir("console-report-utf8");
  SequenceReport r = sample_report(dir / "overlays");
  r.steps[1].outcome["error"] = std::string("glove \xff\xfe lost");
  ASSERT_NO_THROW(write_junit(r, dir / "junit.xml"));
  const std::string x = slurp(dir / "junit.xml");
  EXPECT_EQ(xml_problem(x), "");
  EXPECT_NE(x.find("glove \xEF\xBF\xBD\xEF\xBF\xBD lost"), std::string::npos) << x;  // U+FFFD twice
  ASSERT_NO_THROW(write_html(r, dir / "html"));
  EXPECT_NO_THROW(static_cast<void>(report_json(r, (dir / "html").string(), (dir / "junit.xml").string()).dump(-1, ' ', false, kReplaceInvalidUtf8)));
}

}  // namespace
}  // namespace sta::console
