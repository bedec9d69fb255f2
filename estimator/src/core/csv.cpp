#include "tagvio/core/csv.hpp"

#include <cerrno>
#include <cmath>
#include <cstdlib>

#include "tagvio/core/errors.hpp"

namespace tagvio {
namespace {

std::string trim(const std::string& s) {
  size_t b = 0, e = s.size();
  while (b < e && (s[b] == ' ' || s[b] == '\t' || s[b] == '\r' || s[b] == '\n')) ++b;
  while (e > b && (s[e - 1] == ' ' || s[e - 1] == '\t' || s[e - 1] == '\r' || s[e - 1] == '\n')) --e;
  return s.substr(b, e - b);
}

}  // namespace

bool parseFiniteDouble(const std::string& s, double& out) {
  if (s.empty()) return false;
  errno = 0;
  char* end = nullptr;
  const double v = std::strtod(s.c_str(), &end);
  if (end != s.c_str() + s.size() || errno == ERANGE || !std::isfinite(v)) return false;
  out = v;
  return true;
}

bool parseInt64(const std::string& s, int64_t& out) {
  if (s.empty()) return false;
  errno = 0;
  char* end = nullptr;
  const long long v = std::strtoll(s.c_str(), &end, 10);
  if (end != s.c_str() + s.size() || errno == ERANGE) return false;
  out = static_cast<int64_t>(v);
  return true;
}

CsvReader::CsvReader(const std::string& path, int columns) : path_(path), columns_(columns), in_(path) {
  if (!in_.is_open()) throw InputError(path, 0, "cannot open CSV file");
}

bool CsvReader::next(CsvRow& row) {
  std::string line;
  while (std::getline(in_, line)) {
    ++line_;
    const std::string t = trim(line);
    // comments, headers and blank lines carry no data
    if (t.empty() || t[0] == '#') continue;
    row.line = line_;
    row.fields.clear();
    size_t start = 0;
    while (true) {
      const size_t comma = t.find(',', start);
      row.fields.push_back(trim(t.substr(start, comma == std::string::npos ? std::string::npos : comma - start)));
      if (comma == std::string::npos) break;
      start = comma + 1;
    }
    if (columns_ > 0 && static_cast<int>(row.fields.size()) != columns_)
      fail(row, "expected " + std::to_string(columns_) + " columns, found " + std::to_string(row.fields.size()));
    return true;
  }
  if (in_.bad()) throw InputError(path_, line_, "read error");
  return false;
}

double CsvReader::number(const CsvRow& row, int col, const char* what) const {
  if (col < 0 || col >= static_cast<int>(row.fields.size())) fail(row, std::string("missing column for ") + what);
  double v = 0;
  if (!parseFiniteDouble(row.fields[col], v))
    fail(row, std::string("column ") + std::to_string(col + 1) + " (" + what + "): '" + row.fields[col] +
                  "' is not a finite number");
  return v;
}

int64_t CsvReader::integer(const CsvRow& row, int col, const char* what) const {
  if (col < 0 || col >= static_cast<int>(row.fields.size())) fail(row, std::string("missing column for ") + what);
  int64_t v = 0;
  if (!parseInt64(row.fields[col], v))
    fail(row, std::string("column ") + std::to_string(col + 1) + " (" + what + "): '" + row.fields[col] +
                  "' is not an integer");
  return v;
}

void CsvReader::fail(const CsvRow& row, const std::string& what) const { throw InputError(path_, row.line, what); }

std::vector<CsvRow> readCsv(const std::string& path, int columns) {
  CsvReader r(path, columns);
  std::vector<CsvRow> rows;
  CsvRow row;
  while (r.next(row)) rows.push_back(row);
  return rows;
}

}  // namespace tagvio
