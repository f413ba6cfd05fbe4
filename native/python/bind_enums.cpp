// SPDX-License-Identifier: GPL-3.0-or-later
// Binding of the enum tables (d2vr/enum_table.hpp): Python takes enumerations as strings, and
// every Python user of their names reads them here (the add-on's EnumProperty items, the preview's
// GLSL defines) instead of writing them again.
#include "bindings.hpp"

#include <d2vr/camera.hpp>
#include <d2vr/device_renderer.hpp>
#include <d2vr/enum_table.hpp>
#include <d2vr/filter.hpp>
#include <d2vr/geometry.hpp>
#include <d2vr/interpolation.hpp>
#include <d2vr/manifest.hpp>
#include <d2vr/metrics.hpp>
#include <d2vr/phantom.hpp>
#include <d2vr/preprocess_options.hpp>
#include <d2vr/projection_field.hpp>
#include <d2vr/projection_io.hpp>
#include <d2vr/renderer.hpp>
#include <d2vr/transfer_function.hpp>

#include <functional>
#include <map>

namespace d2vr::python {

namespace {

/// What Python can ask of one table, by the enum's Python name.
struct TableAccess {
    std::function<py::list()> items;                           // [(identifier, label, description)]
    std::function<std::vector<std::string>()> names;           // canonical names
    std::function<std::string(const std::string&)> canonical;  // any spelling -> name
    std::function<std::string(const std::string&)> define;     // any spelling -> GLSL define
};

template <TabledEnum E>
TableAccess access() {
    TableAccess a;
    a.items = [] {
        py::list l;
        for (const auto& e : EnumTable<E>::entries)
            l.append(py::make_tuple(enum_identifier(e.name), std::string(e.label), std::string(e.description)));
        return l;
    };
    a.names = [] {
        std::vector<std::string> v;
        for (std::string_view n : enum_names<E>()) v.emplace_back(n);
        return v;
    };
    a.canonical = [](const std::string& s) { return to_string(parse_enum<E>(s)); };
    a.define = [](const std::string& s) -> std::string {
        if constexpr (EnumTable<E>::glsl_prefix.empty()) {
            throw_error<InvalidArgument>("glsl_define: ", EnumTable<E>::python_name, " does not reach the shaders");
        } else {
            return glsl_define(parse_enum<E>(s));
        }
    };
    return a;
}

template <TabledEnum... E>
std::map<std::string, TableAccess> tables() {
    std::map<std::string, TableAccess> m;
    ((m[std::string(EnumTable<E>::python_name)] = access<E>()), ...);
    return m;
}

const std::map<std::string, TableAccess>& all_tables() {
    static const std::map<std::string, TableAccess> all =
        tables<RenderMode, CullingPolicy, CameraType, SensorFit, Interpolation, GradientMethod, FilterWindow,
               OpacityUnit, RawDtype, AngularWeighting, SampleRegion::Shape, IntensityModel, NonPositiveRatios,
               SheppLoganVariant, SaveOptions::Format, ShortScanWeighting, Beam, TableStorage, DeviceTarget>();
    return all;
}

const TableAccess& table(const std::string& kind) {
    const auto& all = all_tables();
    const auto it = all.find(kind);
    if (it == all.end()) {
        std::string list;
        for (const auto& [k, v] : all) list += (list.empty() ? "" : ", ") + k;
        throw_error<InvalidArgument>("enum table '", kind, "' unknown; expected one of ", list);
    }
    return it->second;
}

}  // namespace

void bind_enums(py::module_& m) {
    m.def(
        "enum_items", [](const std::string& kind) { return table(kind).items(); }, py::arg("kind"),
        "The table of an enumeration ('RenderMode', 'Interpolation', 'FilterWindow', ...) as Blender's\n"
        "EnumProperty items: [(identifier, label, description)], identifier the name in upper case with '_'\n"
        "for '-' (it parses as the name).");
    m.def(
        "enum_names", [](const std::string& kind) { return table(kind).names(); }, py::arg("kind"),
        "The names an enumeration's settings take (the canonical spellings, in table order).");
    m.def(
        "enum_name",
        [](const std::string& kind, const std::string& spelling) { return table(kind).canonical(spelling); },
        py::arg("kind"), py::arg("spelling"),
        "The canonical name of any accepted spelling (an alias, an identifier): enum_name('Interpolation',\n"
        "'CATMULL_ROM') == 'catmull-rom'. Raises InvalidArgument listing the names.");
    m.def(
        "glsl_define",
        [](const std::string& kind, const std::string& spelling) { return table(kind).define(spelling); },
        py::arg("kind"), py::arg("spelling"),
        "The preview shader's define of a value ('RenderMode', 'iso') -> 'D2VR_MODE_ISO' (RenderMode,\n"
        "Interpolation, GradientMethod reach the shaders).");
    m.def(
        "enum_kinds",
        [] {
            std::vector<std::string> v;
            for (const auto& [k, t] : all_tables()) v.push_back(k);
            return v;
        },
        "The enumerations enum_items knows.");
}

}  // namespace d2vr::python
