#include "tagvio/sim/mujoco_handles.hpp"

#include <mujoco/mujoco.h>

#include <array>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "tagvio/core/errors.hpp"

namespace tagvio::sim {

void MjModelDeleter::operator()(mjModel* m) const { mj_deleteModel(m); }
void MjDataDeleter::operator()(mjData* d) const { mj_deleteData(d); }

ModelPtr loadModelFile(const std::string& path) {
  if (!std::filesystem::exists(path)) throw InputError(path, 0, "scene file does not exist");
  std::array<char, 1024> err{};
  mjModel* m = mj_loadXML(path.c_str(), nullptr, err.data(), static_cast<int>(err.size()));
  if (!m) throw InputError(path, 0, std::string("MuJoCo could not load the scene: ") + err.data());
  return ModelPtr(m);
}

ModelPtr loadModelString(const std::string& xml, const std::string& name_for_errors) {
  // MuJoCo 2.2.2 loads XML only by file name: go through a virtual file system entry
  mjVFS vfs;
  mj_defaultVFS(&vfs);
  const std::string fname = "inline_model.xml";
  if (mj_makeEmptyFileVFS(&vfs, fname.c_str(), static_cast<int>(xml.size())) != 0) {
    mj_deleteVFS(&vfs);
    throw RuntimeFailure("MuJoCo VFS is full");
  }
  int idx = mj_findFileVFS(&vfs, fname.c_str());
  std::memcpy(vfs.filedata[idx], xml.data(), xml.size());
  std::array<char, 1024> err{};
  mjModel* m = mj_loadXML(fname.c_str(), &vfs, err.data(), static_cast<int>(err.size()));
  mj_deleteVFS(&vfs);
  if (!m) throw InputError(name_for_errors, 0, std::string("MuJoCo could not load the model: ") + err.data());
  return ModelPtr(m);
}

DataPtr makeData(const mjModel* m) {
  mjData* d = mj_makeData(m);
  if (!d) throw RuntimeFailure("mj_makeData failed");
  return DataPtr(d);
}

}  // namespace tagvio::sim
