#include "simulators/gige/sim_gige_camera.hpp"

#include "algorithms/common/clock.hpp"
#include "algorithms/geometry/pose.hpp"
#include "drivers/camera/frame_info_stamp.hpp"

#include <arv.h>
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <stdexcept>

namespace sta::gige {
namespace {

using Clock = std::chrono::steady_clock;

// GigE Vision bootstrap registers (Aravis keeps their names private): heartbeat timeout (ms)
// and the device strings the SFNC Device* features read.
constexpr guint32 kGevHeartbeatTimeoutRegister = 0x0938;
constexpr guint32 kGevManufacturerNameRegister = 0x0048, kGevModelNameRegister = 0x0068,
                  kGevManufacturerInfoRegister = 0x00a8;
constexpr const char* kVendorName = "STA-EGSE";
constexpr const char* kModelName = "SimGigE";
constexpr const char* kManufacturerInfo = "simulated: renders of the simulated world";

// GainRegister (sim_gige_camera.xml) holds the Gain factor in hundredths.
constexpr double kGainRegisterScale = 100.0;

void write_string(ArvFakeCamera* c, guint32 address, size_t field, const std::string& value) {
  std::string padded = value.substr(0, field - 1);
  padded.resize(field, '\0');
  arv_fake_camera_write_memory(c, address, static_cast<guint32>(field), padded.data());
}

// Aravis reads a device's GenICam file once, at creation: the embedded description goes
// through a private temporary file that is gone as soon as the device exists.
ArvGvFakeCamera* new_device_with_genicam(const std::string& address, const std::string& serial) {
  std::string path = (std::filesystem::temp_directory_path() / "sta-sim-gige-XXXXXX.xml").string();
  const int fd = ::mkstemps(path.data(), 4);
  if (fd < 0) throw std::runtime_error("sim-gige: cannot create a temporary file for the GenICam description");
  const std::string xml = sim_gige_genicam_xml();
  const bool written = ::write(fd, xml.data(), xml.size()) == static_cast<ssize_t>(xml.size());
  ::close(fd);
  ArvGvFakeCamera* dev = written ? arv_gv_fake_camera_new_full(address.c_str(), serial.c_str(), path.c_str()) : nullptr;
  ::unlink(path.c_str());
  if (!written) throw std::runtime_error("sim-gige: cannot write the GenICam description to " + path);
  return dev;
}

bool far_apart(const Pose& a, const Pose& b, double max_m, double max_deg) {
  const Pose d = a.inverse() * b;
  const double angle_deg = Eigen::AngleAxisd(d.rotation()).angle() * 180.0 / M_PI;
  return d.translation().norm() > max_m || angle_deg > max_deg;
}

uint32_t reg(ArvFakeCamera* c, uint32_t address) {
  guint32 v = 0;
  arv_fake_camera_read_register(c, address, &v);
  return v;
}

// Aravis binds its GVCP port with address reuse, so a second device on the same address
// would start and silently share the port with the first: probe it without reuse first.
void require_free_gvcp_port(const std::string& address) {
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_port = htons(3956);
  if (inet_pton(AF_INET, address.c_str(), &a.sin_addr) != 1) return;  // an interface name: Aravis resolves it
  const int fd = ::socket(AF_INET, SOCK_DGRAM, 0);
  if (fd < 0) return;
  const bool taken = ::bind(fd, reinterpret_cast<const sockaddr*>(&a), sizeof a) != 0 && errno == EADDRINUSE;
  ::close(fd);
  if (taken)
    throw std::runtime_error("UDP port 3956 on " + address +
                             " is already taken (another GigE camera or sim-gige is serving there)");
}

}  // namespace

bool pixel_format_served(uint32_t pixel_format) {
  return pixel_format == ARV_PIXEL_FORMAT_MONO_8 || pixel_format == ARV_PIXEL_FORMAT_MONO_12 ||
         pixel_format == ARV_PIXEL_FORMAT_MONO_12_PACKED || pixel_format == ARV_PIXEL_FORMAT_MONO_16;
}

bool encode_pixels(const cv::Mat& dn, uint32_t pixel_format, uint8_t* data, size_t size) {
  if (dn.type() != CV_16UC1 || !pixel_format_served(pixel_format)) return false;
  const size_t n = dn.total();
  const size_t need = pixel_format == ARV_PIXEL_FORMAT_MONO_8          ? n
                      : pixel_format == ARV_PIXEL_FORMAT_MONO_12_PACKED ? n * 3 / 2
                                                                        : n * 2;
  if (size < need) return false;
  const cv::Mat src = dn.isContinuous() ? dn : dn.clone();
  const auto* p = src.ptr<uint16_t>();
  if (pixel_format == ARV_PIXEL_FORMAT_MONO_8) {
    // Mono8 is the 12-bit DN >> 4, as SimCamera serves it.
    for (size_t k = 0; k < n; ++k) data[k] = static_cast<uint8_t>(std::min<int>(255, p[k] >> 4));
  } else if (pixel_format == ARV_PIXEL_FORMAT_MONO_12_PACKED) {
    size_t k = 0;
    for (; k + 1 < n; k += 2, data += 3) {
      const unsigned a = std::min<unsigned>(p[k], 4095), b = std::min<unsigned>(p[k + 1], 4095);
      data[0] = static_cast<uint8_t>(a >> 4);
      data[1] = static_cast<uint8_t>(((b & 0xF) << 4) | (a & 0xF));
      data[2] = static_cast<uint8_t>(b >> 4);
    }
    if (k < n) data[0] = static_cast<uint8_t>(std::min<unsigned>(p[k], 4095) >> 4);  // odd count: 8 MSBs fit
  } else {
    // Mono12 and Mono16 carry the 12-bit DN unchanged, little-endian (what AravisCamera and
    // the pipelines expect).
    std::memcpy(data, p, n * 2);
  }
  return true;
}

SimGigeCamera::SimGigeCamera(GigeWorld world, std::function<PoseSample()> sample_pose, SimGigeOptions options)
    : world_(std::move(world)), sample_pose_(std::move(sample_pose)), options_(std::move(options)) {
  if (!sample_pose_) throw std::invalid_argument("no pose source");
  if (options_.heartbeat_timeout_ms < 500) throw std::invalid_argument("--heartbeat-timeout-ms must be >= 500");
  rays_ = render::make_ray_table(world_.cam, world_.render_options.threads);
  if (world_.expose_options.prnu)
    prnu_ = render::prnu_gain(world_.cam, world_.expose_options.camera_seed, {0, 0, world_.cam.width, world_.cam.height});
}

SimGigeCamera::~SimGigeCamera() { stop(); }

void SimGigeCamera::start() {
  if (device_) return;
  require_free_gvcp_port(options_.interface_address);
  ArvGvFakeCamera* dev = new_device_with_genicam(options_.interface_address, options_.serial);
  if (!dev || !arv_gv_fake_camera_is_running(dev)) {
    if (dev) g_object_unref(dev);
    throw std::runtime_error("cannot serve a GigE Vision device on '" + options_.interface_address +
                             "' (no such interface or address)");
  }
  ArvFakeCamera* fake = arv_gv_fake_camera_get_fake_camera(dev);
  size_t xml_size = 0;
  if (!arv_fake_camera_get_genicam_xml(fake, &xml_size) || xml_size == 0) {
    g_object_unref(dev);
    throw std::runtime_error("sim-gige: Aravis did not load the GenICam description");
  }
  write_string(fake, kGevManufacturerNameRegister, 32, kVendorName);
  write_string(fake, kGevModelNameRegister, 32, kModelName);
  write_string(fake, kGevManufacturerInfoRegister, 48, kManufacturerInfo);
  arv_fake_camera_write_register(fake, ARV_FAKE_CAMERA_REGISTER_GAIN_RAW, static_cast<guint32>(kGainRegisterScale));
  // The ICD sensor (scaled), full frame by default, and a heartbeat timeout that outlasts a render.
  arv_fake_camera_write_register(fake, ARV_FAKE_CAMERA_REGISTER_SENSOR_WIDTH, static_cast<guint32>(world_.cam.width));
  arv_fake_camera_write_register(fake, ARV_FAKE_CAMERA_REGISTER_SENSOR_HEIGHT, static_cast<guint32>(world_.cam.height));
  arv_fake_camera_write_register(fake, ARV_FAKE_CAMERA_REGISTER_X_OFFSET, 0);
  arv_fake_camera_write_register(fake, ARV_FAKE_CAMERA_REGISTER_Y_OFFSET, 0);
  arv_fake_camera_write_register(fake, ARV_FAKE_CAMERA_REGISTER_WIDTH, static_cast<guint32>(world_.cam.width));
  arv_fake_camera_write_register(fake, ARV_FAKE_CAMERA_REGISTER_HEIGHT, static_cast<guint32>(world_.cam.height));
  arv_fake_camera_write_register(fake, ARV_FAKE_CAMERA_REGISTER_PIXEL_FORMAT, ARV_PIXEL_FORMAT_MONO_16);
  arv_fake_camera_write_register(fake, kGevHeartbeatTimeoutRegister, static_cast<guint32>(options_.heartbeat_timeout_ms));
  {
    std::lock_guard lock(mutex_);
    stop_ = false;
  }
  worker_ = std::thread([this] { worker_loop(); });
  arv_fake_camera_set_fill_pattern(fake, &SimGigeCamera::fill_trampoline, this);
  device_ = dev;
}

void SimGigeCamera::stop() {
  {
    std::lock_guard lock(mutex_);
    stop_ = true;
  }
  cv_.notify_all();  // a fill waiting for a render returns at once
  if (device_) {
    g_object_unref(device_);  // joins the device thread
    device_ = nullptr;
  }
  if (worker_.joinable()) worker_.join();
}

SimGigeStats SimGigeCamera::stats() const {
  std::lock_guard lock(mutex_);
  return stats_;
}

// A new settled pose starts a new epoch: at the first idle sample after a motion, or when
// the idle pose jumped (a move that started and ended between two samples).
void SimGigeCamera::observe_locked(const PoseSample& s) {
  if (s.moving) {
    moving_ = true;
    return;
  }
  if (!epoch_pose_ || moving_ ||
      far_apart(*epoch_pose_, s.T_base_cam, options_.settled_jump_m, options_.settled_jump_deg)) {
    ++epoch_;
    epoch_pose_ = s.T_base_cam;
    moving_ = false;
    cv_.notify_all();
  }
}

void SimGigeCamera::worker_loop() {
  std::unique_lock lock(mutex_);
  while (!stop_) {
    lock.unlock();
    const PoseSample s = sample_pose_();
    lock.lock();
    observe_locked(s);
    if (!moving_ && epoch_pose_ && (!latest_ || latest_->epoch != epoch_)) {
      auto r = std::make_shared<Render>();
      r->epoch = epoch_;
      r->T_base_cam = *epoch_pose_;
      lock.unlock();
      const auto t0 = Clock::now();
      try {
        const Pose T_cam_scene = r->T_base_cam.inverse() * world_.T_base_scene;
        r->e_per_s = render::render_irradiance(world_.scene, world_.cam, *rays_, T_cam_scene, world_.render_options).e_per_s;
      } catch (const std::exception& e) {
        // The target behind the camera: the camera sees the empty background.
        std::fprintf(stderr, "sim-gige: render at the current pose failed (%s): serving a dark frame\n", e.what());
        r->e_per_s = cv::Mat(world_.cam.height, world_.cam.width, CV_32F, cv::Scalar(0));
      }
      const double ms = ms_since(t0);
      lock.lock();
      latest_ = std::move(r);
      ++stats_.renders;
      stats_.last_render_ms = ms;
      cv_.notify_all();
      continue;
    }
    cv_.wait_for(lock, options_.poll_period);
  }
}

void SimGigeCamera::clear_faults() {
  std::lock_guard lock(mutex_);
  faults_cleared_ = true;  // fill() then exposes every frame at the register's value
}

void SimGigeCamera::fill_trampoline(ArvBuffer* buffer, void* self, unsigned exposure_us, unsigned gain_raw,
                                    unsigned pixel_format) {
  static_cast<SimGigeCamera*>(self)->fill(buffer, exposure_us, gain_raw, pixel_format);
}

// Runs on the device thread, once per frame.
void SimGigeCamera::fill(ArvBuffer* buffer, unsigned exposure_us, unsigned gain_raw, unsigned pixel_format) {
  ArvFakeCamera* fake = arv_gv_fake_camera_get_fake_camera(device_);
  // arv_buffer_get_data reports the received size, still 0 here; the device checked before
  // this call that the buffer holds the current payload.
  auto* data = static_cast<uint8_t*>(const_cast<void*>(arv_buffer_get_data(buffer, nullptr)));
  const size_t size = arv_fake_camera_get_payload(fake);
  if (!data) return;
  const PoseSample s = sample_pose_();
  const auto t0 = Clock::now();
  std::shared_ptr<const Render> r;
  uint64_t frame_index = 0;
  {
    std::unique_lock lock(mutex_);
    observe_locked(s);
    bool waited = false;
    if (!moving_) {
      const auto current = [&] { return stop_ || moving_ || (latest_ && latest_->epoch == epoch_); };
      waited = !current();
      if (!cv_.wait_for(lock, options_.max_fill_wait, current)) ++stats_.late_frames;
    } else {
      ++stats_.motion_frames;
      cv_.wait_for(lock, options_.max_fill_wait, [&] { return stop_ || latest_ != nullptr; });
    }
    if (waited) ++stats_.waited_frames;
    stats_.max_fill_wait_ms = std::max(stats_.max_fill_wait_ms, ms_since(t0));
    r = latest_;
    frame_index = frame_index_++;
    if ((options_.miss_exposure_after >= 0 || options_.stuck_exposure_after >= 0) && !faults_cleared_) {
      const bool changed = exposure_us != register_exposure_us_;
      const bool stuck = options_.stuck_exposure_after >= 0 && frame_index > 0 &&
                         frame_index >= static_cast<uint64_t>(options_.stuck_exposure_after);
      const bool miss = changed && !exposure_missed_ && frame_index > 0 && options_.miss_exposure_after >= 0 &&
                        frame_index >= static_cast<uint64_t>(options_.miss_exposure_after);
      if (miss) exposure_missed_ = true;  // once
      if (changed && !miss && !stuck) sensor_exposure_us_ = exposure_us;
      register_exposure_us_ = exposure_us;
      if (sensor_exposure_us_ != exposure_us) ++stats_.missed_exposure_frames;
      exposure_us = sensor_exposure_us_;
    }
  }

  // The window the client asked for, clipped to the sensor.
  const int sw = world_.cam.width, sh = world_.cam.height;
  cv::Rect roi(static_cast<int>(reg(fake, ARV_FAKE_CAMERA_REGISTER_X_OFFSET)),
               static_cast<int>(reg(fake, ARV_FAKE_CAMERA_REGISTER_Y_OFFSET)),
               static_cast<int>(reg(fake, ARV_FAKE_CAMERA_REGISTER_WIDTH)),
               static_cast<int>(reg(fake, ARV_FAKE_CAMERA_REGISTER_HEIGHT)));
  roi &= cv::Rect(0, 0, sw, sh);
  std::memset(data, 0, size);
  if (!r || roi.empty()) return;
  if (!pixel_format_served(pixel_format)) {
    std::lock_guard lock(mutex_);
    if (!warned_format_)
      std::fprintf(stderr,
                   "sim-gige: pixel format 0x%08x is not served (Mono8, Mono12, Mono12Packed, Mono16): frames are black\n",
                   pixel_format);
    warned_format_ = true;
    return;
  }
  // GainRegister holds hundredths of the factor; 0 (never written) is unity.
  const double gain = gain_raw == 0 ? 1.0 : std::max(1.0, gain_raw / kGainRegisterScale);
  const auto t1 = Clock::now();
  const cv::Mat dn = expose_window(world_, r->e_per_s, prnu_, roi, static_cast<double>(exposure_us), gain, frame_index);
  if (!encode_pixels(dn, pixel_format, data, size)) return;
  const bool sixteen_bit = pixel_format == ARV_PIXEL_FORMAT_MONO_16 || pixel_format == ARV_PIXEL_FORMAT_MONO_12;
  if (options_.frame_info && sixteen_bit && roi.area() >= kFrameInfoWords) {
    write_frame_info_stamp(data, exposure_us, gain);
  }
  std::lock_guard lock(mutex_);
  ++stats_.frames_served;
  stats_.last_expose_ms = ms_since(t1);
}

}  // namespace sta::gige
