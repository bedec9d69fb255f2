#pragma once
/// @file csv.hpp
/// A small strict CSV reader for numeric sensor logs (EuRoC data.csv, corner CSVs).
///
/// Rules: lines whose first non-blank character is `#` are comments/headers and blank lines are skipped;
/// fields are separated by `,` and trimmed of spaces, tabs and a trailing `\r`; every data row must have the
/// expected number of columns. Every error is an InputError naming the file and the 1-based line.
#include <cstdint>
#include <fstream>
#include <string>
#include <vector>

namespace tagvio {

/// One data row: its 1-based line number in the file and its trimmed fields.
struct CsvRow {
  long line = 0;
  std::vector<std::string> fields;
};

/// Streaming reader over one CSV file.
class CsvReader {
 public:
  /// Opens `path`; throws InputError if the file cannot be opened. `columns` > 0 enforces the column count.
  explicit CsvReader(const std::string& path, int columns = -1);
  /// Reads the next data row into `row`; false at the end of the file. Throws InputError on a wrong column count.
  bool next(CsvRow& row);
  const std::string& path() const { return path_; }

  /// Strict number parsing of field `col` of `row` (whole field, finite values only); `what` names the column
  /// in the error message.
  double number(const CsvRow& row, int col, const char* what = "value") const;
  /// Strict signed 64-bit integer parsing (e.g. nanosecond timestamps).
  int64_t integer(const CsvRow& row, int col, const char* what = "value") const;
  /// Throws InputError at `row` with `what`.
  [[noreturn]] void fail(const CsvRow& row, const std::string& what) const;

 private:
  std::string path_;
  int columns_;
  std::ifstream in_;
  long line_ = 0;
};

/// Reads every data row of `path` (see CsvReader).
std::vector<CsvRow> readCsv(const std::string& path, int columns = -1);

/// Strict parsing of a whole string as a finite double / int64; nullopt-free: returns false on failure.
bool parseFiniteDouble(const std::string& s, double& out);
bool parseInt64(const std::string& s, int64_t& out);

}  // namespace tagvio
