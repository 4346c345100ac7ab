#pragma once
// The `spheremap` subcommands: each is Run<Name>(argc, argv) over the libraries (COLMAP style);
// argv[0] is the subcommand name. Each returns the process exit code.

namespace spheremap::cli {

int RunSynth(int argc, char** argv);
int RunBuildGt(int argc, char** argv);
int RunBuild(int argc, char** argv);
int RunExportTrajectory(int argc, char** argv);
int RunExportGeoJson(int argc, char** argv);
int RunInspect(int argc, char** argv);
int RunExportCloud(int argc, char** argv);
int RunBenchStore(int argc, char** argv);
int RunOdometry(int argc, char** argv);
int RunEval(int argc, char** argv);
int RunBenchRegister(int argc, char** argv);
int RunBenchPeers(int argc, char** argv);
int RunRegister(int argc, char** argv);
int RunLocalize(int argc, char** argv);
int RunIngest(int argc, char** argv);
int RunDemo(int argc, char** argv);
int RunBenchStream(int argc, char** argv);
int RunRender(int argc, char** argv);
int RunMapDiff(int argc, char** argv);
int RunBenchStereo(int argc, char** argv);
int RunBenchServer(int argc, char** argv);
int RunTrainPlaces(int argc, char** argv);
int RunBenchPlaces(int argc, char** argv);
int RunRelocalise(int argc, char** argv);
int RunToken(int argc, char** argv);
int RunCheck(int argc, char** argv);
int RunBackup(int argc, char** argv);
int RunCopy(int argc, char** argv);
int RunLoadtest(int argc, char** argv);
int RunBenchFleet(int argc, char** argv);

}  // namespace spheremap::cli
