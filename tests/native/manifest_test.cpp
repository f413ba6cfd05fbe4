// SPDX-License-Identifier: GPL-3.0-or-later
// Hostile and messy manifests (issue 13): deep nesting, duplicate keys, numbers out of range,
// byte order of numpy dtype codes, declared counts, non-regular files, symlink loops, angles in
// the wrong unit, geometry out of range, file content in messages, view selection and the
// repeated end view of a 360-degree scan, and the Savu folder layout found by the loader.
#include "io_test_util.hpp"

#include <d2vr/angles.hpp>
#include <d2vr/error.hpp>
#include <d2vr/file_checks.hpp>
#include <d2vr/geometry.hpp>
#include <d2vr/manifest.hpp>
#include <d2vr/projection_io.hpp>

#include <gtest/gtest.h>

#include <sys/stat.h>

#include <cstdint>
#include <fstream>
#include <limits>
#include <string>
#include <vector>

namespace {

using namespace d2vr;
using namespace d2vr_io_test;

constexpr double kDeg = kPi / 180.0;

struct Manifests : ::testing::Test {
    TempDir tmp;
    ProjectionSet set = blob_set(4, 3, 10, 0.0);
    fs::path manifest = tmp / "m.json";
    void SetUp() override { save_projection_set(set, tmp / "good"); }
    void write(const std::string& body) { write_text(manifest, body); }
    std::string folder() const { return "{\"format\": \"folder\", \"directory\": \"good/images\"}"; }
    std::string standard(const std::string& images_json, const std::string& angles = "\"list\": [0, 45, 90, 135]",
                         const std::string& extra = "", const std::string& unit = "deg") {
        return "{\"d2vr_manifest\": 1, \"angles\": {\"unit\": \"" + unit + "\", " + angles + "}, \"images\": " +
               images_json + ", \"intensity\": {\"model\": \"line-integral\"}" + extra + "}";
    }
    /// A raw float32 stack of `frames` x 1 x 2 (values i, i + 0.5) and its images object.
    std::string raw_stack(std::size_t frames) {
        std::vector<float> v;
        for (std::size_t i = 0; i < frames; ++i) v.insert(v.end(), {float(i), float(i) + 0.5f});
        std::ofstream(tmp / "s.raw", std::ios::binary).write(reinterpret_cast<const char*>(v.data()), v.size() * 4);
        return "{\"format\": \"raw\", \"file\": \"s.raw\", \"dtype\": \"float32\", \"shape\": [" + std::to_string(frames) +
               ", 1, 2]}";
    }
};

// ---------------------------------------------------------------- JSON itself

TEST_F(Manifests, DeepNestingIsRefusedWhileParsingNotSerialised) {
    // Item 2: an array 100 000 deep crashed nlohmann's serializer while the message was built.
    const std::string deep = std::string(100000, '[') + std::string(100000, ']');
    write(standard(folder(), "\"list\": [0, 45, 90, 135]", ", \"description\": " + deep));
    expect_error<InvalidArgument>([&] { load_projection_set(manifest); },
                                  {"m.json", "description", "nested more than 64 levels", "at most 64"});
    // 64 levels are fine (metadata may hold anything).
    write(standard(folder(), "\"list\": [0, 45, 90, 135]", ", \"metadata\": {\"a\": " + std::string(62, '[') +
                                                              std::string(62, ']') + "}"));
    EXPECT_NO_THROW(read_manifest(manifest));
}

TEST_F(Manifests, MessagesQuoteOnlyABoundedSnippetOfAValue) {
    // A wrong-typed value 60 levels deep and 100 000 wide: the message holds a short snippet.
    std::string wide = "[";
    for (int i = 0; i < 100000; ++i) wide += (i ? ",\"" : "\"") + std::string(30, 'x') + "\"";
    wide += "]";
    write(standard(folder(), "\"list\": [0, 45, 90, 135]", ", \"description\": " + std::string(60, '[') + wide +
                                                              std::string(60, ']')));
    try {
        read_manifest(manifest);
        ADD_FAILURE() << "no exception";
    } catch (const InvalidArgument& e) {
        const std::string msg = e.what();
        EXPECT_NE(msg.find("description must be a string"), std::string::npos) << msg;
        EXPECT_LT(msg.size(), 400u) << msg;
    }
}

TEST_F(Manifests, DuplicateKeysAreRefusedNamingTheKey) {
    write("{\"d2vr_manifest\": 1, \"d2vr_manifest\": 1}");
    expect_error<InvalidArgument>([&] { read_manifest(manifest); }, {"m.json", "(top level)", "'d2vr_manifest' twice"});
    write(standard(folder(), "\"list\": [0, 45, 90, 135]",
                   ", \"detector\": {\"center_of_rotation_px\": 4, \"center_of_rotation_px\": 5}"));
    expect_error<InvalidArgument>([&] { read_manifest(manifest); }, {"detector has the key 'center_of_rotation_px' twice"});
}

TEST_F(Manifests, NumbersOutOfRangeAreTypedErrors) {
    // Item 10: 1e999 escaped as nlohmann's out_of_range.
    write(standard(folder(), "\"list\": [0, 45, 90, 135]", ", \"detector\": {\"pixel_size_mm\": 1e999}"));
    expect_error<InvalidArgument>([&] { read_manifest(manifest); }, {"m.json", "not valid JSON", "1e999"});
}

// ---------------------------------------------------------------- raw byte order (item 4)

TEST_F(Manifests, NumpyDtypeCodesKeepTheirByteOrder) {
    // Big-endian uint16 values 1 .. 120 (4 x 3 x 10): ">u2" must read them as they are.
    std::vector<unsigned char> be;
    for (int k = 0; k < 120; ++k) be.insert(be.end(), {static_cast<unsigned char>((k + 1) >> 8), static_cast<unsigned char>((k + 1) & 0xff)});
    std::ofstream(tmp / "be.raw", std::ios::binary).write(reinterpret_cast<const char*>(be.data()), be.size());
    auto raw = [&](const std::string& dtype, const std::string& extra = "") {
        return "{\"format\": \"raw\", \"file\": \"be.raw\", \"dtype\": \"" + dtype + "\", \"shape\": [4, 3, 10]" + extra + "}";
    };
    for (const char* code : {">u2", ">U2"}) {
        write(standard(raw(code), "\"list\": [0, 45, 90, 135]", ", \"detector\": {\"center_of_rotation_px\": 4.5}"));
        const LoadResult r = load_projection_set(manifest);
        for (int k = 0; k < 120; ++k) ASSERT_EQ(r.set.data()[k], float(k + 1)) << code << " at " << k;
    }
    write(standard(raw("uint16", ", \"endian\": \"big\""), "\"list\": [0, 45, 90, 135]",
                   ", \"detector\": {\"center_of_rotation_px\": 4.5}"));
    EXPECT_EQ(load_projection_set(manifest).set.data()[1], 2.0f);
    // "<u2" reads the same bytes little-endian: 1 -> 256.
    write(standard(raw("<u2"), "\"list\": [0, 45, 90, 135]", ", \"detector\": {\"center_of_rotation_px\": 4.5}"));
    EXPECT_EQ(load_projection_set(manifest).set.data()[0], 256.0f);
    EXPECT_EQ(read_manifest(manifest).images.raw.big_endian, false);
    // Disagreeing settings and '|' on a 2-byte type are refused.
    write(standard(raw(">u2", ", \"endian\": \"little\"")));
    expect_error<InvalidArgument>([&] { read_manifest(manifest); }, {"images.endian", "'little'", "'>u2'", "big-endian"});
    write(standard(raw("|u2")));
    expect_error<InvalidArgument>([&] { read_manifest(manifest); }, {"images.dtype", "'|u2'", "1-byte"});
    write(standard(raw("|u1")));
    EXPECT_NO_THROW(read_manifest(manifest));
}

// ---------------------------------------------------------------- declared counts (item 5)

TEST_F(Manifests, DeclaredCountsAreBoundedBeforeAnythingIsAllocated) {
    write(standard(folder(), "\"start\": 0, \"step\": 1e-6, \"count\": 100000000"));
    expect_error<InvalidArgument>([&] { read_manifest(manifest); }, {"angles.count", "100000000", "at most 1000000"});
    write(standard("{\"format\": \"raw\", \"file\": \"s.raw\", \"dtype\": \"float32\", \"shape\": [2000000000, 1, 1]}"));
    expect_error<InvalidArgument>([&] { read_manifest(manifest); }, {"images.shape[0]", "2000000000", "at most 1000000"});
}

// ---------------------------------------------------------------- non-regular files (item 7)

TEST_F(Manifests, FifosFoldersAndDevicesAreRefusedBeforeOpening) {
    ASSERT_EQ(mkfifo((tmp / "fifo").c_str(), 0600), 0);
    write(standard(folder(), "\"file\": \"fifo\""));
    expect_error<IoError>([&] { read_manifest(manifest); }, {"m.json", "angles.file", "fifo", "FIFO", "regular file"});
    write(standard("{\"format\": \"raw\", \"file\": \"fifo\", \"dtype\": \"float32\", \"shape\": [4, 3, 10]}"));
    expect_error<IoError>([&] { read_manifest(manifest); }, {"images.file", "FIFO"});
    write(standard(folder(), "\"list\": [0, 45, 90, 135]").replace(
        standard(folder(), "\"list\": [0, 45, 90, 135]").find("{\"model\": \"line-integral\"}"),
        std::string("{\"model\": \"line-integral\"}").size(), "{\"model\": \"counts\", \"flat\": \"good\"}"));
    expect_error<IoError>([&] { read_manifest(manifest); }, {"intensity.flat", "is a folder"});
    write(standard("{\"format\": \"hdf5\", \"file\": \"/dev/null\"}"));
    expect_error<IoError>([&] { read_manifest(manifest); }, {"images.file", "/dev/null", "character device"});
    expect_error<IoError>([&] { read_manifest(tmp / "fifo"); }, {"manifest", "FIFO"});
    expect_error<IoError>([&] { load_projection_set(tmp / "fifo.h5"); }, {"does not exist"});
    fs::rename(tmp / "fifo", tmp / "fifo.h5");
    expect_error<IoError>([&] { load_projection_set(tmp / "fifo.h5"); }, {"fifo.h5", "FIFO"});
}

TEST_F(Manifests, SymlinkLoopsAreTypedErrorsOrIgnoredWhenNotViews) {
    // Item 10: a loop among the images was a bare std::filesystem_error.
    fs::create_symlink(tmp / "good" / "images" / "loop.tif", tmp / "good" / "images" / "loop.tif");
    write(standard(folder()));
    expect_error<IoError>([&] { read_manifest(manifest); }, {"loop.tif", "cannot be examined"});
    // A loop the pattern does not match is not looked at.
    write(standard("{\"format\": \"folder\", \"directory\": \"good/images\", \"pattern\": \"proj_*.tif\"}"));
    EXPECT_EQ(read_manifest(manifest).images.files.size(), 4u);
    expect_error<IoError>([&] { detail::require_regular_file(tmp / "good" / "images" / "loop.tif", "here", "field"); },
                          {"here: field", "loop.tif", "cannot be examined"});
}

// ---------------------------------------------------------------- angle units (item 8)

TEST_F(Manifests, DegreesLabelledRadiansAreRefusedWithWhatWasMeant) {
    write(standard(folder(), "\"list\": [0, 60, 120, 180]", "", "rad"));
    expect_error<GeometryError>([&] { load_projection_set(manifest); },
                                {"m.json", "angles (unit rad)", "10313", "looks like degrees", "unit_check"});
    const std::string centre = ", \"detector\": {\"center_of_rotation_px\": 4.5}";
    write(standard(folder(), "\"list\": [0, 60, 120, 180], \"unit_check\": false", centre, "rad"));
    EXPECT_NO_THROW(load_projection_set(manifest));
    LoadOptions o;
    o.angle_unit_check = false;
    write(standard(folder(), "\"list\": [0, 60, 120, 180]", centre, "rad"));
    EXPECT_NO_THROW(load_projection_set(manifest, o));
    // The override: degrees passed as angles_rad.
    LoadOptions d;
    d.angles_rad = std::vector<double>{0.0, 45.0, 90.0, 135.0};
    write(standard(folder()));
    expect_error<GeometryError>([&] { load_projection_set(manifest, d); }, {"options.angles_rad", "looks like degrees"});
}

TEST_F(Manifests, RadiansLabelledDegreesAreRefusedForManyViews) {
    // 91 views over pi "degrees": a 3.1 degree scan of 91 views is radians written as degrees.
    write(standard(raw_stack(91), "\"start\": 0, \"step\": 0.0349, \"count\": 91",
                   ", \"detector\": {\"center_of_rotation_px\": 0.5}"));
    expect_error<GeometryError>([&] { load_projection_set(manifest); }, {"angles (unit deg)", "looks like radians"});
    // 50 views or fewer: a narrow scan is possible, no check.
    write(standard(raw_stack(50), "\"start\": 0, \"step\": 0.0349, \"count\": 50",
                   ", \"detector\": {\"center_of_rotation_px\": 0.5}"));
    EXPECT_NO_THROW(load_projection_set(manifest));
    // Radians passed as angles_deg (the binding says "deg").
    write(standard(raw_stack(91), "\"start\": 0, \"step\": 2, \"count\": 91",
                   ", \"detector\": {\"center_of_rotation_px\": 0.5}"));
    LoadOptions o;
    o.angles_override_unit = "deg";
    o.angles_rad = std::vector<double>(91);
    for (std::size_t i = 0; i < 91; ++i) (*o.angles_rad)[i] = 0.0349 * double(i) * kDeg;
    expect_error<GeometryError>([&] { load_projection_set(manifest, o); }, {"options.angles_deg", "looks like radians"});
}

// ---------------------------------------------------------------- geometry ranges (item 11)

TEST_F(Manifests, CentresMustLieOnTheDetector) {
    write(standard(folder(), "\"list\": [0, 45, 90, 135]", ", \"detector\": {\"center_row_px\": 1e300}"));
    expect_error<GeometryError>([&] { load_projection_set(manifest); }, {"center_row_px", "1e+300", "-0.5 .. 2.5"});
    write(standard(folder(), "\"list\": [0, 45, 90, 135]", ", \"detector\": {\"center_of_rotation_px\": -0.5}"));
    expect_error<GeometryError>([&] { load_projection_set(manifest); }, {"center_of_rotation_px is -0.5", "strictly inside"});
    ParallelGeometry g = set.geometry();
    g.cor_offset_px = 1e6;
    expect_error<GeometryError>([&] { ProjectionSet(set.data(), 4, 3, 10, g); }, {"cor_offset_px", "expected 0 < u < 10"});
    g.cor_offset_px = -5.0;  // u = 0: covered radius 0
    expect_error<GeometryError>([&] { ProjectionSet(set.data(), 4, 3, 10, g); }, {"cor_offset_px", "strictly inside"});
    g.cor_offset_px = 0.0;
    g.center_v_px = 1e300;
    expect_error<GeometryError>([&] { ProjectionSet(set.data(), 4, 3, 10, g); }, {"center_v_px", "65536"});
}

TEST(AngularWeights, NonFiniteAnglesAreRefused) {
    expect_error<GeometryError>([] { angular_weights({0.0, std::nan(""), 1.0}, AngularWeighting::gaps); },
                                {"angular_weights", "angles_rad[1]", "nan", "finite"});
}

// ---------------------------------------------------------------- file content in messages (item 12)

TEST_F(Manifests, AngleFileErrorsEchoNoForeignContent) {
    TempDir elsewhere;
    write_text(elsewhere / "passwd", "root:x:0:0:root:/root:/bin/bash\n");
    write(standard(folder(), "\"file\": \"" + (elsewhere / "passwd").string() + "\""));
    expect_error<InvalidArgument>([&] { read_manifest(manifest); }, {"line 1, column 1 is not a number"});
    try {
        read_manifest(manifest);
    } catch (const InvalidArgument& e) {
        EXPECT_EQ(std::string(e.what()).find("root:"), std::string::npos) << e.what();
    }
    // A symlink in the folder to a foreign file is not the folder's own either.
    fs::create_symlink(elsewhere / "passwd", tmp / "angles.txt");
    write(standard(folder(), "\"file\": \"angles.txt\""));
    expect_error<InvalidArgument>([&] { read_manifest(manifest); }, {"line 1, column 1 is not a number"});
    // The folder's own file: a snippet of at most 32 printable characters.
    fs::remove(tmp / "angles.txt");
    write_text(tmp / "angles.txt", "0 45\n90 \x01" + std::string(100, 'z') + "\n");
    try {
        read_manifest(manifest);
        ADD_FAILURE() << "no exception";
    } catch (const InvalidArgument& e) {
        const std::string msg = e.what();
        EXPECT_NE(msg.find("line 2, column 4 has '?" + std::string(31, 'z') + "...'"), std::string::npos) << msg;
        EXPECT_EQ(msg.find(std::string(32, 'z')), std::string::npos) << msg;
    }
}

// ---------------------------------------------------------------- views (real scans)

struct FullTurn : ::testing::Test {
    TempDir tmp;
    // 12 views over 360 deg (0, 30, ..., 330) saved, then view 12 = view 0 again at 360 deg.
    ProjectionSet set = blob_set(12, 3, 16, 0.5, 360.0);
    void SetUp() override {
        save_projection_set(set, tmp / "s");
        fs::copy_file(tmp / "s" / "images" / "proj_00000.tif", tmp / "s" / "images" / "proj_00012.tif");
    }
    LoadResult load(const std::string& views = "") {
        write_text(tmp / "m.json",
                   "{\"d2vr_manifest\": 1, \"angles\": {\"unit\": \"deg\", \"start\": 0, \"step\": 30, \"count\": 13}, "
                   "\"images\": {\"format\": \"folder\", \"directory\": \"s/images\"}, \"detector\": "
                   "{\"center_of_rotation_px\": 8}, \"intensity\": {\"model\": \"line-integral\"}" + views + "}");
        return load_projection_set(tmp / "m.json");
    }
};

TEST_F(FullTurn, RepeatedEndViewIsDroppedWithANote) {
    const LoadResult r = load();
    ASSERT_EQ(r.set.views(), 12u);
    EXPECT_EQ(r.report.raw_shape[0], 13u);
    EXPECT_EQ(r.report.views.back(), 11u);
    ASSERT_FALSE(r.report.notes.empty());
    EXPECT_NE(r.report.notes.back().find("view 12 (360 deg) repeats view 0"), std::string::npos) << r.report.notes.back();
    EXPECT_EQ(r.set.data(), set.data());
}

TEST_F(FullTurn, ViewsBlockSelectsImagesAndAnglesAlike) {
    // range [0, 12), every 2nd, without view 4: views 0, 2, 6, 8, 10.
    const LoadResult r = load(", \"views\": {\"range\": [0, 12], \"step\": 2, \"skip\": [4]}");
    const std::vector<std::size_t> expect{0, 2, 6, 8, 10};
    ASSERT_EQ(r.report.views, expect);
    const std::size_t n = 3 * 16;
    for (std::size_t j = 0; j < expect.size(); ++j) {
        EXPECT_NEAR(r.set.geometry().angles_rad[j], 30.0 * kDeg * double(expect[j]), 1e-12);
        for (std::size_t k = 0; k < n; ++k) ASSERT_EQ(r.set.data()[j * n + k], set.data()[expect[j] * n + k]);
    }
    // Every 3rd of all 13 keeps 0 and 12 (= 360 deg): the repeat is dropped from the selection too.
    EXPECT_EQ(load(", \"views\": {\"step\": 3}").report.views, (std::vector<std::size_t>{0, 3, 6, 9}));
    // The normalised manifest keeps the block.
    EXPECT_NE(manifest_to_json(read_manifest(tmp / "m.json")).find("\"views\""), std::string::npos);
}

TEST_F(FullTurn, ViewsOutOfRangeNameTheFieldAndTheCount) {
    expect_error<InvalidArgument>([&] { load(", \"views\": {\"range\": [0, 20]}"); },
                                  {"views.range is [0, 20)", "13 stored views"});
    expect_error<InvalidArgument>([&] { load(", \"views\": {\"skip\": [3, 13]}"); },
                                  {"views.skip[1] is 13", "[0, 12]"});
    expect_error<InvalidArgument>([&] { load(", \"views\": {\"range\": [5, 6], \"skip\": [5]}"); }, {"keeps no view"});
    expect_error<InvalidArgument>([&] { load(", \"views\": {\"step\": 0}"); }, {"views.step", ">= 1"});
    expect_error<InvalidArgument>([&] { load(", \"views\": {\"every\": 2}"); }, {"views", "unknown key 'every'", "skip"});
}

TEST(ViewSelection, RepeatedEndViewNeedsAFullTurnAndOnlyTheLastView) {
    EXPECT_TRUE(last_view_repeats_first({0.0, kPi, 2.0 * kPi}));
    EXPECT_TRUE(last_view_repeats_first({-kPi, 0.0, kPi - 1e-6}));   // within 0.01 deg of a full turn
    EXPECT_FALSE(last_view_repeats_first({-kPi, 0.0, kPi - 1e-3}));  // 0.057 deg short of it
    EXPECT_TRUE(last_view_repeats_first({0.1, 1.0, 2.0, 0.1 + 2.0 * kPi + 0.005 * kDeg}));
    EXPECT_FALSE(last_view_repeats_first({0.1, 1.0, 2.0, 0.1 + 2.0 * kPi + 0.02 * kDeg}));
    EXPECT_FALSE(last_view_repeats_first({0.0, 1e-7, 2e-7}));
}

// ---------------------------------------------------------------- layouts

TEST(RealData, SavuFolderLoadsWithoutAManifest) {
    D2VR_REQUIRE_SHARED_DATA(data);
    const LoadResult r = load_projection_set(data / "savu_image_test");
    EXPECT_EQ(r.set.views(), 91u);
    EXPECT_EQ(r.set.rows(), 135u);
    EXPECT_EQ(r.set.cols(), 160u);
    // The same as the hand-written manifest (angles.txt lines 11-101, -88.2 .. 91.8 deg).
    TempDir tmp;
    write_text(tmp / "savu.json", savu_manifest(data, "85.84"));
    const LoadResult ref = load_projection_set(tmp / "savu.json");
    EXPECT_EQ(r.set.geometry().angles_rad, ref.set.geometry().angles_rad);
    EXPECT_EQ(r.set.data(), ref.set.data());
    EXPECT_NEAR(r.set.geometry().angles_rad.front(), -88.2 * kDeg, 1e-4 * kDeg);  // angles.txt line 11
    EXPECT_NEAR(r.report.center_of_rotation_px, 85.8, 0.5);               // data README
    EXPECT_EQ(r.report.flat_frames, 1u);
    EXPECT_EQ(r.report.dark_frames, 1u);
}

TEST(ProjectionIo, FolderWithoutManifestOrLayoutSaysSo) {
    TempDir tmp;
    expect_error<IoError>([&] { load_projection_set(tmp.path()); }, {"no manifest.json", "Savu"});
}

}  // namespace
