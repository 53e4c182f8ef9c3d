// The acquisition and localization pipelines the daemon calls: the live auto-exposure and
// HDR bracket (server/acquisition) and "localize a capture" (server/localize), the very code
// sta-localize runs offline.
#pragma once

#include "server/daemon/config.hpp"
#include "server/daemon/hardware.hpp"

namespace sta::daemon {

void attach_pipelines(Hardware& hw, const DaemonConfig& config, const Icd& icd);

}  // namespace sta::daemon
