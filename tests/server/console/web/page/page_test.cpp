// The web console's page (server/console/web/page.html) in a real browser: headless Chromium
// driven over the DevTools protocol (chromium.hpp) against `sta console-web` and a real
// `sta egsed` on the simulated hardware, all as processes. Skipped where no Chromium is
// installed. Run in a private network namespace (DDS on a fixed domain): docs/consoles.md.
//
// Every check waits on what the page shows (its DOM), never on a capture taken at a fixed
// moment: `chromium --dump-dom` / `--screenshot` capture the page just after its load event,
// before its event stream has delivered anything (docs/consoles.md, "Checking the page").
#include "tests/server/console/web/page/chromium.hpp"
#include "tests/server/console/web/web_process.hpp"

#include <gtest/gtest.h>

#include <cstdlib>
#include <fstream>

namespace sta::test {
namespace {

// The text a selector's element shows ("" when there is none yet).
std::string text(Chromium& b, const std::string& selector) {
  const auto v = b.eval("(document.querySelector(" + json(selector).dump() + ") || {}).innerText || ''");
  return v.is_string() ? v.get<std::string>() : "";
}

std::string base64_decode(const std::string& in) {
  static const std::string abc = "ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/";
  std::string out;
  unsigned bits = 0;
  int n = 0;
  for (const char c : in) {
    const auto at = abc.find(c);
    if (at == std::string::npos) continue;  // '=' padding
    bits = (bits << 6) | static_cast<unsigned>(at);
    if ((n += 6) >= 8) out.push_back(static_cast<char>((bits >> (n -= 8)) & 0xff));
  }
  return out;
}

TEST(WebConsolePage, ShowsTheSnapshotThenEveryLaterEventInChromium) {
  const auto binary = Chromium::find();
  if (!binary)
    GTEST_SKIP() << "no Chromium here ($STA_CHROMIUM if set, else chromium, chromium-browser or google-chrome on PATH): "
                    "the page's browser test needs one (Debian: apt install chromium)";
  Server s("web-page", 169);
  s.start();
  Web web(s.dir, "web", s.domain);
  web.wait_for_server("egsed-web-page");
  Chromium b(*binary, s.dir);
  auto why = [&] { return "page log:\n" + b.log_text() + "console-web: " + web.proc->err(); };
  b.navigate(web.url());

  // From the snapshot: the server's card, its start-up events, the console's domain.
  EXPECT_TRUE(wait_until([&] { return text(b, "#servers .server h3").find("egsed-web-page") != std::string::npos; }))
      << text(b, "#servers") << "\n" << why();
  EXPECT_EQ(text(b, "#link"), "live") << why();
  EXPECT_NE(text(b, "#consoleinfo").find("domain 169"), std::string::npos) << text(b, "#consoleinfo");
  EXPECT_NE(text(b, "#events").find("egsed-web-page up"), std::string::npos) << text(b, "#events");
  // Later events: a Status (only its handler writes the delay) and the arm's Telemetry.
  EXPECT_TRUE(wait_until([&] { return text(b, "#delay").find("status delay") != std::string::npos; })) << why();
  EXPECT_TRUE(wait_until([&] { return text(b, "#servers").find("Hz") != std::string::npos; })) << text(b, "#servers");

  // A ping sent through the page's own form: its row reaches "succeeded" only by the stream's
  // `command` events (the POST answers 202 "sent"), and its answer shows among the domain's.
  ASSERT_TRUE(wait_until([&] {
    return b.eval("document.getElementById('server').value === 'egsed-web-page' && "
                  "[...document.getElementById('kind').options].some(o => o.value === 'ping')") == json(true);
  })) << why();
  b.eval("document.getElementById('kind').value = 'ping'; document.getElementById('kind').dispatchEvent(new Event('change')); "
         "document.querySelector('#cmdform button[type=submit]').click()");
  auto row_with = [&](const std::string& kind, const std::string& state) {
    return b.eval("[...document.querySelectorAll('#commands tr')].some(r => r.cells[2].innerText === " + json(kind).dump() +
                  " && r.cells[3].innerText.startsWith(" + json(state).dump() + "))") == json(true);
  };
  EXPECT_TRUE(wait_until([&] { return row_with("ping", "succeeded"); })) << text(b, "#commands") << "\n"
                                                                         << text(b, "#formerror") << "\n" << why();
  EXPECT_TRUE(wait_until([&] { return text(b, "#answers").find("succeeded") != std::string::npos; })) << text(b, "#answers");
  EXPECT_EQ(text(b, "#formerror"), "");
  // One sent by the API, not by this page: the stream alone brings it.
  const auto [code, sent] = web.post(R"({"kind": "get_status"})", false);
  ASSERT_EQ(code, 202) << sent.dump();
  EXPECT_TRUE(wait_until([&] { return row_with("get_status", "succeeded"); })) << text(b, "#commands") << "\n" << why();
  // A refusal is shown as the console's answer, naming the field.
  b.eval("document.getElementById('kind').value = 'set_exposure'; document.getElementById('kind').dispatchEvent(new Event('change')); "
         "document.getElementById('p-exposure_us').value = '\"long\"'; document.querySelector('#cmdform button[type=submit]').click()");
  EXPECT_TRUE(wait_until([&] { return text(b, "#formerror").find("400: params.exposure_us") != std::string::npos; }))
      << text(b, "#formerror") << "\n" << why();

  // By hand (docs/consoles.md): STA_WEB_SCREENSHOT=FILE.png saves what the page shows now.
  if (const char* shot = std::getenv("STA_WEB_SCREENSHOT"); shot && *shot) {
    const auto png = b.call("Page.captureScreenshot", {{"format", "png"}});
    std::ofstream(shot, std::ios::binary) << base64_decode(png.value("data", ""));
  }
}

}  // namespace
}  // namespace sta::test
